// BVH traversal of one SIMD packet, 2x2 or the ISA's wide one (packet.h) (after Wald, Benthin, Wagner, Slusallek 2001 and
// Wald, Boulos, Shirley 2007): a node is entered if any active lane's ray overlaps it, the
// nearer child (by the lanes' smallest entry distance) is visited first, and popped
// subtrees are skipped once no lane can still find a closer hit in them.
//
// Each lane only ever tests the boxes and triangles its own ray reaches: a lane that
// misses a node is masked off in its whole subtree, exactly as a single ray would never
// enter it. That keeps every lane's answer identical to the single-ray answer. (Any-hit
// searches may also test one triangle from the cache below first: any hit ends them with
// the same answer.)
#pragma once

#include "../simd/isa.h"

#include <array>
#include <type_traits>

#include "../accel/bvh_build.h"
#include "../accel/bvh_node.h"
#include "../accel/stats.h"
#include "hit_update.h"
#include "packet.h"
#include "query.h"
#include "slab_packet.h"
#include "triangle_packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

// The leaf triangle (an index into Bvh::tris) that last blocked a lane of an any-hit
// packet, which a thread's next packet tests before it walks the tree (Haines & Greenberg's
// shadow cache, 1986): neighbouring AO and shadow rays are often blocked by the same wall.
// A hit on it is a hit of the ray, which is all an any-hit search answers, so the cache
// changes the work, never an answer.
struct BlockerCache {
    static constexpr std::uint32_t kNone = ~0u;
    std::uint32_t tri = kNone;
};

namespace detail {

// trace_bvh_packet's search; kOneOctant: the packet heads into one octant, so its box
// tests choose their planes once per axis (slab_interval_packet).
template <Query kQuery, bool kOneOctant, class VF>
void trace_bvh_packet_search(const Bvh& bvh, const RayPacket<VF>& packet, PacketHitsOf<VF>& best,
                             typename VF::Mask& occluded, TraceStats& stats, BlockerCache* blockers) {
    using VB = typename VF::Mask;
    const BvhNode* nodes = bvh.nodes.data();
    VB active = packet.valid;  // any-hit: lanes still searching
    const VF missed(kInfinity);
    if constexpr (kQuery == Query::Any) {
        if (blockers && blockers->tri != BlockerCache::kNone) {
            stats.tri_tests += VF::kWidth;
            PacketTriangleHitOf<VF> th;
            const VB hit = intersect_triangle_packet(packet, bvh.tris[blockers->tri], active, best.cull, th);
            occluded = occluded | hit;
            active = andnot(active, hit);
            if (active.none()) return;
        }
    }

    // A pushed subtree: its node, the lanes whose ray overlaps its box and, for closest-hit
    // searches, their entry distances, checked against the hits found since. Any-hit
    // searches keep no distances: their culling distance is the rays' own tmax, which the
    // box test has already clipped the lanes to (16 entry distances made an entry 16 times
    // larger, and a stack push a 64-byte store). Measured with the one-octant box test:
    // shadow and AO rays 1.05-1.08x as fast.
    struct ClosestEntry {
        std::uint32_t node;
        VF t_entry;
        VB lanes;
    };
    struct AnyEntry {
        std::uint32_t node;
        VB lanes;
    };
    using Entry = std::conditional_t<kQuery == Query::Closest, ClosestEntry, AnyEntry>;
    const auto entry = [](std::uint32_t node, VF t_entry, VB lanes) {
        if constexpr (kQuery == Query::Closest) return Entry{node, t_entry, lanes};
        else return Entry{node, lanes};
    };
    // The lanes of a pushed subtree still searching within their culling distance.
    const auto reachable = [&](const Entry& e) {
        if constexpr (kQuery == Query::Closest) return e.lanes & active & (e.t_entry <= best.cull);
        else return e.lanes & active;
    };
    std::array<Entry, kBvhMaxDepth + 1> stack;
    int top = 0;

    VF t_root;
    ++stats.box_tests;
    VB lanes = active & slab_test_packet<kOneOctant>(nodes[0], packet, best.cull, t_root);  // lanes inside `current`
    if (lanes.none()) return;
    std::uint32_t current = 0;

    while (true) {
        const BvhNode& node = nodes[current];
        bool descended = false;
        if (node.is_leaf()) {
            for (std::uint32_t i = node.first, end = node.first + node.count; i < end; ++i) {
                const LeafTriangle& tri = bvh.tris[i];
                stats.tri_tests += VF::kWidth;
                PacketTriangleHitOf<VF> th;
                const VB hit = intersect_triangle_packet(packet, tri, lanes & active, best.cull, th);
                if (hit.none()) continue;
                if constexpr (kQuery == Query::Any) {
                    if (blockers) blockers->tri = i;
                    occluded = occluded | hit;
                    active = andnot(active, hit);
                    if (active.none()) return;
                } else {
                    merge_packet_hits(packet, hit, th, tri.prim, best);
                }
            }
        } else {
            const std::uint32_t left = node.first;
            VF t_left, t_right;
            stats.box_tests += 2;
            const VB searching = lanes & active;
            const VB hit_left = searching & slab_test_packet<kOneOctant>(nodes[left], packet, best.cull, t_left);
            const VB hit_right = searching & slab_test_packet<kOneOctant>(nodes[left + 1], packet, best.cull, t_right);
            if (hit_left.any() && hit_right.any()) {
                // Nearer child first, except for wide packets' any-hit searches, which stop
                // at the first blocker wherever it lies: for them the two reductions over
                // 8 or 16 lanes cost more than the order saves (measured: shadow and AO
                // rays about 3 % faster in node order).
                constexpr bool kOrderChildren = kQuery == Query::Closest || VF::kWidth <= 4;
                bool left_first = true;
                if constexpr (kOrderChildren) {
                    const VF entry_left = select(hit_left, t_left, missed);
                    const VF entry_right = select(hit_right, t_right, missed);
                    left_first = reduce_min(entry_left) <= reduce_min(entry_right);
                }
                stack[top++] = left_first ? entry(left + 1, t_right, hit_right) : entry(left, t_left, hit_left);
                current = left_first ? left : left + 1;
                lanes = left_first ? hit_left : hit_right;
                descended = true;
            } else if (hit_left.any() || hit_right.any()) {
                current = hit_left.any() ? left : left + 1;
                lanes = hit_left.any() ? hit_left : hit_right;
                descended = true;
            }
        }
        if (descended) continue;
        // Pop the next subtree that some lane can still reach before its culling distance.
        while (top > 0 && reachable(stack[top - 1]).none()) --top;
        if (top == 0) break;
        --top;
        current = stack[top].node;
        lanes = reachable(stack[top]);
    }
}

}  // namespace detail

// Counting convention: one box test per packet/box test and one triangle test per
// lane of a packet/triangle test (the work the SIMD unit does), summed over the call.
// `best` must have been started with begin_packet_search(). Any-hit searches given
// `blockers` test its triangle first and record in it the triangle that blocks a lane.
template <Query kQuery, class VF>
void trace_bvh_packet(const Bvh& bvh, const RayPacket<VF>& packet, PacketHitsOf<VF>& best, typename VF::Mask& occluded,
                      TraceStats& stats, BlockerCache* blockers = nullptr) {
    if (bvh.tris.empty() || packet.valid.none()) return;
    stats.rays += static_cast<std::uint64_t>(__builtin_popcount(static_cast<unsigned>(packet.valid.bits())));
    if (packet.one_octant) {
        detail::trace_bvh_packet_search<kQuery, true>(bvh, packet, best, occluded, stats, blockers);
    } else {
        detail::trace_bvh_packet_search<kQuery, false>(bvh, packet, best, occluded, stats, blockers);
    }
}

TANDEM_ISA_END
}  // namespace tandem
