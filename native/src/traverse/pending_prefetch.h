// Starts loading what a kd subtree pushed on the single-ray stack reads first: its root's
// children, or its leaf's references. The subtree is popped after the near child's walk,
// and the deep ones are cold in the cache; the load then overlaps that walk instead of
// stalling the pop. (The pushed node itself sits beside the near child, which is read
// next anyway.) Used by any-hit searches only. Measured on the bench's rays, alternating
// processes (AMD EPYC, AVX-512): single AO rays 1.10-1.15x as fast, shadow rays
// 1.01-1.10x; closest-hit rays lost 2-5 % with it (their first hit culls most pending
// subtrees, so the loads were spent for nothing). Tried and left out: the same in the kd
// packet kernel and its lone-lane walks (0.98x), and in the BVH's single and packet
// kernels (0.98-1.03x: the pushed node's box line is already loaded there).
#pragma once

#include "../simd/isa.h"

#include <cstdint>

#include "../accel/kd_node.h"
#include "../core/prefetch.h"

namespace tandem {
TANDEM_ISA_BEGIN

inline void prefetch_pending_subtree(const KdTree& kd, std::uint32_t node_index) {
    const KdNode& node = kd.nodes[node_index];
    prefetch(node.is_leaf() ? static_cast<const void*>(kd.refs.data() + node.first_ref())
                            : static_cast<const void*>(kd.nodes.data() + node.below_child()));
}

TANDEM_ISA_END
}  // namespace tandem
