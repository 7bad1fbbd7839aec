// kd-tree traversal of a ray bundle (8x8 by default, 16 packets of 2x2; up to 16x16), after the paper's extension of
// Reshetov, Soupikov & Hurley 2005 ("Multi-level ray tracing algorithm"): instead of one
// entry point, the bundle's interval frustum walks the tree once, front to back, and
// recovers every inner and leaf node it overlaps; the packets then start from those
// leaves directly, so no packet repeats the inner-node steps the bundle shares.
//
// The walk is interleaved with the packets: each leaf the frustum reaches is handed to
// every packet that is not finished, and the walk stops when all packets are. A lane
// tests a leaf's triangles only if its own ray overlaps the leaf box; it is finished once
// its culling distance lies before the exit of a leaf its ray overlaps (ordered early
// exit: all later leaves start behind that exit). Bundles whose frustum is undefined
// (mixed direction signs, zero direction components) or whose rays do not share one
// origin are traced as packets.
#pragma once

#include <array>
#include <cstdint>

#include "../accel/kd_node.h"
#include "../accel/stats.h"
#include "bvh_bundle.h"
#include "frustum.h"
#include "hit_update.h"
#include "kd_packet.h"
#include "kd_single.h"
#include "packet.h"
#include "query.h"
#include "slab_packet.h"
#include "triangle_packet.h"

namespace tandem {

template <Query kQuery>
void trace_kd_bundle(const KdTree& kd, const RayPacket4* packets, int count, BundleResult& result,
                     TraceStats& stats) {
    vbool4 searching[kMaxBundlePackets];  // lanes that may still find a (closer) hit
    int live = detail::begin_bundle_search(packets, count, result, searching);
    if (kd.tris.empty() || live == 0) return;
    ++stats.bundles;
    const IntervalFrustum frustum(packets, searching, count);
    // The leaf walk pays off when the frustum is tight: rays from one origin (camera rays).
    // Rays from scattered origins (shadow rays from surface points) make a frustum that
    // overlaps far more leaves than any of its rays, so they go packet by packet.
    const bool common_origin = frustum.valid && frustum.org_lo[0] == frustum.org_hi[0] &&
                               frustum.org_lo[1] == frustum.org_hi[1] && frustum.org_lo[2] == frustum.org_hi[2];
    if (!common_origin) {
        ++stats.bundle_fallbacks;
        for (int p = 0; p < count; ++p) trace_kd_packet<kQuery>(kd, packets[p], result.hits[p], result.occluded[p], stats);
        return;
    }
    detail::count_bundle_rays(searching, count, stats);

    auto frustum_tmax = [&] {
        float m = -kInfinity;
        for (int p = 0; p < count; ++p) {
            if (searching[p].any()) m = std::max(m, reduce_max(select(searching[p], result.hits[p].cull, vfloat4(-kInfinity))));
        }
        return m;
    };
    float tmax_all = frustum_tmax();

    struct Entry {
        std::uint32_t node;
        BBox box;
    };
    std::array<Entry, kKdMaxDepth + 1> stack;
    int top = 0;
    detail::PacketMailbox mailboxes[kMaxBundlePackets];
    ++stats.frustum_tests;
    ++stats.box_tests;
    if (!frustum.may_hit(kd.bounds, tmax_all)) return;
    stack[top++] = {0, kd.bounds};

    while (top > 0 && live > 0) {
        const Entry entry = stack[--top];
        const KdNode& node = kd.nodes[entry.node];
        if (!node.is_leaf()) {
            const int a = node.axis();
            const std::uint32_t below = node.below_child();
            Entry lower{below, entry.box}, upper{below + 1, entry.box};
            lower.box.upper[a] = node.split();
            upper.box.lower[a] = node.split();
            const bool lower_first = !frustum.negative[a];
            const Entry& first = lower_first ? lower : upper;
            const Entry& second = lower_first ? upper : lower;
            stats.frustum_tests += 2;
            stats.box_tests += 2;
            // Push the far child first so the near one is walked first.
            if (frustum.may_hit(second.box, tmax_all)) stack[top++] = second;
            if (frustum.may_hit(first.box, tmax_all)) stack[top++] = first;
            continue;
        }
        if (node.ref_count() == 0) continue;
        for (int p = 0; p < count; ++p) {
            if (searching[p].none()) continue;
            const RayPacket4& packet = packets[p];
            PacketHits& best = result.hits[p];
            vfloat4 t_entry, t_exit;
            ++stats.box_tests;
            // Clip first: the operands of & are unsequenced, so reading t_entry in the same
            // expression could see the previous leaf's value (it did at -O0 and under ASan).
            const vbool4 overlaps = detail::clip_packet_to_box(entry.box, packet, t_entry, t_exit);
            const vbool4 inside = searching[p] & overlaps & (t_entry <= best.cull);
            if (inside.none()) continue;
            for (std::uint32_t i = node.first_ref(), end = i + node.ref_count(); i < end; ++i) {
                const vbool4 lanes = inside & searching[p];
                if (mailboxes[p].seen(kd.refs[i], lanes.bits())) continue;
                const LeafTriangle& tri = kd.tris[kd.refs[i]];
                stats.tri_tests += kPacketWidth;
                PacketTriangleHit th;
                const vbool4 hit = intersect_triangle_packet(packet, tri, lanes, best.cull, th);
                if (hit.none()) continue;
                if constexpr (kQuery == Query::Any) {
                    result.occluded[p] = result.occluded[p] | hit;
                    searching[p] = andnot(searching[p], hit);
                    if ((inside & searching[p]).none()) break;
                } else {
                    merge_packet_hits(packet, hit, th, tri.prim, best);
                }
            }
            // Ordered early exit per lane: a hit (with its tie slack) before this leaf's
            // exit cannot be beaten by a leaf behind it (the exit is widened; so is the cull).
            const vbool4 finished = inside & (widen_far(best.cull) <= t_exit);
            searching[p] = andnot(searching[p], finished);
            if (searching[p].none()) --live;
        }
        if constexpr (kQuery == Query::Closest) tmax_all = frustum_tmax();
    }
}

}  // namespace tandem
