// Memory layout of a built kd-tree: triangles renumbered in the order the leaves first
// reference them (depth-first), so a traversal that walks neighbouring leaves reads
// neighbouring triangles instead of jumping through the scene's original order.
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include "kd_node.h"

namespace tandem {

inline void order_kd_triangles_by_leaves(KdTree& kd) {
    constexpr std::uint32_t kUnseen = std::numeric_limits<std::uint32_t>::max();
    std::vector<std::uint32_t> new_index(kd.tris.size(), kUnseen);
    std::vector<LeafTriangle> ordered;
    ordered.reserve(kd.tris.size());
    // Leaves appear in kd.refs depth-first within the serial top and within each subtree
    // built in parallel (appended one after another); walking refs front to back walks
    // neighbouring leaves one after another.
    for (std::uint32_t& ref : kd.refs) {
        if (new_index[ref] == kUnseen) {
            new_index[ref] = static_cast<std::uint32_t>(ordered.size());
            ordered.push_back(kd.tris[ref]);
        }
        ref = new_index[ref];
    }
    // Triangles no leaf references (non-finite ones) keep a slot so sizes stay as reported.
    for (std::size_t i = 0; i < kd.tris.size(); ++i) {
        if (new_index[i] == kUnseen) ordered.push_back(kd.tris[i]);
    }
    kd.tris.swap(ordered);
}

}  // namespace tandem
