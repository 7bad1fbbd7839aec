// kd-tree traversal of a 2x2 SIMD packet (Wald, Benthin, Wagner, Slusallek 2001): all
// lanes step through the split planes together with per-lane intervals. The packet takes
// the children of a node in the order of most of its lanes; a lane whose direction sign
// differs on that axis gets its near and far intervals swapped, so every lane still
// visits exactly the children its own interval overlaps, only in the packet's order (its
// early exit then comes later, its answer stays the same: hits are accepted anywhere up
// to the lane's culling distance). So mixed-sign packets (shading and AO rays at
// creases) stay one packet instead of splitting into sub-packets and lone lanes. Each
// lane performs the single-ray kernel's arithmetic (kd_single.h) and so gets its answer.
#pragma once

#include "../simd/isa.h"

#include <array>

#include "../accel/kd_node.h"
#include "../accel/stats.h"
#include "../simd/vfloat4.h"
#include "hit_update.h"
#include "kd_single.h"
#include "packet.h"
#include "query.h"
#include "slab_packet.h"
#include "triangle_packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

namespace detail {

inline vbool4 clip_packet_to_box(const BBox& box, const RayPacket4& p, vfloat4& t0, vfloat4& t1) {
    const float lower[3] = {box.lower.x, box.lower.y, box.lower.z};
    const float upper[3] = {box.upper.x, box.upper.y, box.upper.z};
    return slab_interval_packet(lower, upper, p, p.tmin, p.tmax, t0, t1);
}

// Packet mailbox: a triangle is skipped if it was already tested with every lane that
// would test it now.
struct PacketMailbox {
    static constexpr int kSize = 8;  // a power of two
    std::uint32_t prims[kSize] = {~0u, ~0u, ~0u, ~0u, ~0u, ~0u, ~0u, ~0u};
    int masks[kSize] = {};
    int next = 0;

    bool seen(std::uint32_t prim, int lanes) {
        for (int k = 0; k < kSize; ++k) {
            if (prims[k] == prim && (lanes & ~masks[k]) == 0) return true;
        }
        prims[next] = prim;
        masks[next] = lanes;
        next = (next + 1) & (kSize - 1);
        return false;
    }
};

// The shear constants of lane `lane`: those RayShear computes for the lane's ray.
inline RayShear lane_shear(const RayPacket4& p, int lane) {
    RayShear shear(Vec3f{0.0f, 0.0f, 1.0f});
    shear.kx = p.kx[lane];
    shear.ky = p.ky[lane];
    shear.kz = p.kz[lane];
    shear.sx = p.sx[lane];
    shear.sy = p.sy[lane];
    shear.sz = p.sz[lane];
    return shear;
}

// Lane `lane` of the packet against one triangle with the scalar watertight test: the
// packet's shear constants are those RayShear computes for the lane's ray, so the test,
// and the closest-hit merge below (merge_packet_hits' rule), give that lane of the packet
// test exactly. Returns whether the lane hit (a closest hit is merged into `best`).
template <Query kQuery>
bool lane_hits_triangle(const RayPacket4& p, int lane, const LeafTriangle& tri, PacketHits& best) {
    const RayShear shear = lane_shear(p, lane);
    const Vec3f origin{p.org[0][lane], p.org[1][lane], p.org[2][lane]};
    TriangleHit th;
    if (!intersect_triangle(origin, shear, tri.p0, tri.p1, tri.p2, p.tmin[lane], best.cull[lane], th)) return false;
    if constexpr (kQuery == Query::Any) return true;
    const float best_t = best.t[lane];
    if (th.t < best_t || (th.t == best_t && tri.prim < static_cast<std::uint32_t>(best.prim[lane]))) {
        const vbool4 mask = vbool4::from_bits(1 << lane);
        const float slack_end = th.t + kTieSlack * (th.t + p.reach[lane]);
        const float tmax = p.tmax[lane];
        best.t = select(mask, vfloat4(th.t), best.t);
        best.cull = select(mask, vfloat4(slack_end < tmax ? slack_end : tmax), best.cull);
        best.u = select(mask, vfloat4(th.u), best.u);
        best.v = select(mask, vfloat4(th.v), best.v);
        best.prim[lane] = static_cast<std::int32_t>(tri.prim);
    }
    return true;
}

// A lane that is the only one left in a subtree walks it alone, with the single-ray
// kernel's step (kd_single.h), which costs about half a packet step: incoherent packets
// (AO rays from one point, reflections off curved surfaces) spend most of their steps
// with one lane. The walk shares the packet's mailbox and culling distance, so the
// lane visits what it would visit in the packet loop, and tests each triangle with the
// scalar watertight test, bit for bit the packet test's lane.
template <Query kQuery>
void walk_lane_subtree(const KdTree& kd, const RayPacket4& p, int lane, std::uint32_t root, float t0, float t1,
                       const vfloat4 axis_reach_packet[3], PacketHits& best, vbool4& occluded, vbool4& active,
                       PacketMailbox& mailbox, std::uint64_t& steps, std::uint64_t& tri_tests) {
    float org[3], inv_dir[3], axis_reach[3];
    bool parallel[3];
    std::uint32_t near_side[3];  // child the lane enters first on a split of this axis: 0 below, 1 above
    for (int a = 0; a < 3; ++a) {
        org[a] = p.org[a][lane];
        inv_dir[a] = p.inv_dir[a][lane];
        axis_reach[a] = axis_reach_packet[a][lane];
        const float d = p.dir[a][lane];
        parallel[a] = d == 0.0f;
        near_side[a] = d > 0.0f ? 0u : 1u;
    }
    const RayShear shear = lane_shear(p, lane);
    const Vec3f origin{org[0], org[1], org[2]};
    const float tmin = p.tmin[lane], tmax = p.tmax[lane], reach = p.reach[lane];
    const int bit = 1 << lane;
    float cull = best.cull[lane];
    // The lane's best hit, kept in scalars and stored back at the end.
    float best_t = best.t[lane], best_u = 0.0f, best_v = 0.0f;
    std::uint32_t best_prim = static_cast<std::uint32_t>(best.prim[lane]);
    bool improved = false;

    struct Entry {
        std::uint32_t node;
        float t0, t1;
    };
    std::array<Entry, kKdMaxDepth + 1> stack;
    int top = 0;
    std::uint32_t current = root;
    // As in the single-ray kernel, only the start and the pops need the interval checks.
    t1 = t1 < cull ? t1 : cull;
    if (!(t0 <= t1)) return;
    while (true) {
        const KdNode& node = kd.nodes[current];
        if (!node.is_leaf()) {
            ++steps;
            const int a = node.axis();
            const float split = node.split();
            const std::uint32_t below = node.below_child();
            if (parallel[a]) {
                if (org[a] == split) stack[top++] = {below + 1, t0, t1};
                current = org[a] <= split ? below : below + 1;
                continue;
            }
            const float t_split = (split - org[a]) * inv_dir[a];
            const float slack = kTieSlack * (std::fabs(t_split) + axis_reach[a]);
            // Child indices by arithmetic: a branch on the side would follow the axis, which
            // changes from node to node unpredictably.
            const std::uint32_t first = below + near_side[a];
            const std::uint32_t second = below + (near_side[a] ^ 1u);
            const float near_limit = t_split + slack;
            const float far_limit = t_split - slack;
            const bool need_first = !(near_limit < t0);
            const bool need_second = !(far_limit > t1);
            if (need_first) {
                if (need_second) stack[top++] = {second, std::max(t0, far_limit), t1};
                current = first;
                t1 = std::min(t1, near_limit);
                continue;
            }
            if (need_second) {
                current = second;
                t0 = std::max(t0, far_limit);
                continue;
            }
        } else {
            for (std::uint32_t i = node.first_ref(), end = i + node.ref_count(); i < end; ++i) {
                if (mailbox.seen(kd.refs[i], bit)) continue;
                const LeafTriangle& tri = kd.tris[kd.refs[i]];
                ++tri_tests;
                TriangleHit th;
                if (!intersect_triangle(origin, shear, tri.p0, tri.p1, tri.p2, tmin, cull, th)) continue;
                if constexpr (kQuery == Query::Any) {
                    const vbool4 hit = vbool4::from_bits(bit);
                    occluded = occluded | hit;
                    active = andnot(active, hit);
                    return;
                } else {
                    if (th.t < best_t || (th.t == best_t && tri.prim < best_prim)) {
                        best_t = th.t;
                        best_u = th.u;
                        best_v = th.v;
                        best_prim = tri.prim;
                        improved = true;
                        const float slack_end = th.t + kTieSlack * (th.t + reach);
                        cull = slack_end < tmax ? slack_end : tmax;
                    }
                }
            }
        }
        while (top > 0 && stack[top - 1].t0 > cull) --top;
        if (top == 0) break;
        --top;
        current = stack[top].node;
        t0 = stack[top].t0;
        t1 = stack[top].t1 < cull ? stack[top].t1 : cull;
    }
    if (improved) {
        const vbool4 mask = vbool4::from_bits(bit);
        best.t = select(mask, vfloat4(best_t), best.t);
        best.cull = select(mask, vfloat4(cull), best.cull);
        best.u = select(mask, vfloat4(best_u), best.u);
        best.v = select(mask, vfloat4(best_v), best.v);
        best.prim[lane] = static_cast<std::int32_t>(best_prim);
    }
}

// Per-axis constants of a packet's traversal.
struct PacketAxes {
    bool positive[3];       // the packet's child order: that of most of its lanes
    float org_ref[3];       // mixed packets: the origin whose side of a plane is visited first
    vbool4 toward_above[3], toward_below[3];  // non-parallel lanes by direction sign
    bool any_parallel[3];   // some lane parallel to this axis' planes
    vbool4 swapped[3];      // non-parallel lanes whose near child is the packet's second one
    vfloat4 axis_reach[3];  // |origin / direction| per lane, scales the tie slack
};

// The packet loop. kMixed: some lane is swapped or parallel on some axis; without, every
// lane takes the children in the packet's order, so the step needs no per-lane swap.
// Closest hit: every lane of `lanes` is active throughout; any hit: `active` loses the
// lanes that hit, and the culling distance stays each ray's tmax.
template <Query kQuery, bool kMixed>
void traverse_kd_packet(const KdTree& kd, const RayPacket4& p, vbool4 lanes, vfloat4 t0, vfloat4 t1,
                        const PacketAxes& axes, PacketHits& best, vbool4& occluded, vbool4& active,
                        std::uint64_t& steps, std::uint64_t& tri_tests) {
    struct Entry {
        std::uint32_t node;
        vfloat4 t0, t1;
        vbool4 lanes;
    };
    std::array<Entry, kKdMaxDepth + 1> stack;
    int top = 0;
    std::uint32_t current = 0;
    PacketMailbox mailbox;
    const vfloat4 zero(0.0f);
    // A lane's interval is clipped to its culling distance here and at each pop: a child's
    // interval is a non-empty part of its parent's, and the cull shrinks only in leaves, so
    // the nodes in between need no check (any hit: the cull never moves at all).
    t1 = vmin(t1, best.cull);
    lanes = lanes & (t0 <= t1);

    while (true) {
        const KdNode& node = kd.nodes[current];
        const int lane_bits = lanes.bits();
        if (lane_bits != 0 && !node.is_leaf()) {
            if (!(lane_bits & (lane_bits - 1))) {
                const int lane = first_lane(lane_bits);
                walk_lane_subtree<kQuery>(kd, p, lane, current, t0[lane], t1[lane], axes.axis_reach, best, occluded,
                                          active, mailbox, steps, tri_tests);
            } else {
                ++steps;
                const int a = node.axis();
                const vfloat4 split(node.split());
                const std::uint32_t below = node.below_child();
                const vfloat4 t_split = (split - p.org[a]) * p.inv_dir[a];
                const vfloat4 slack = vfloat4(kTieSlack) * (vabs(t_split) + axes.axis_reach[a]);
                // Mixed packets take first the child on the side of the (first lane's) origin:
                // every lane starting there needs it, so the lanes stay together on the way
                // down to the origin's leaf, and an occluder near the origin ends an any-hit
                // search soonest. Packets of one direction sign take the lanes' near child.
                bool below_first = axes.positive[a];
                if constexpr (kMixed) below_first = !(axes.org_ref[a] > node.split());
                const std::uint32_t first = below_first ? below : below + 1;
                const std::uint32_t second = below_first ? below + 1 : below;
                const vfloat4 near_end = vmin(t1, t_split + slack), far_start = vmax(t0, t_split - slack);
                vfloat4 first_t0 = t0, first_t1 = near_end, second_t0 = far_start, second_t1 = t1;
                vbool4 need_first, need_second;
                if constexpr (kMixed) {
                    // A lane whose near child by its direction sign is the packet's second one
                    // (`swapped`) gets its near and far intervals traded; always blended.
                    const vbool4 swapped = select(vbool4(below_first), axes.toward_below[a], axes.toward_above[a]);
                    first_t0 = select(swapped, far_start, t0);
                    first_t1 = select(swapped, t1, near_end);
                    second_t0 = select(swapped, t0, far_start);
                    second_t1 = select(swapped, near_end, t1);
                    need_first = lanes & (first_t0 <= first_t1);
                    need_second = lanes & (second_t0 <= second_t1);
                    // Lanes parallel to the plane: the side of their origin, or both when in the plane.
                    if (axes.any_parallel[a]) {
                        const vbool4 parallel = lanes & (p.dir[a] == zero);
                        const vbool4 on_below = parallel & (p.org[a] <= split);
                        const vbool4 on_above = parallel & (p.org[a] >= split);
                        need_first = select(parallel, first == below ? on_below : on_above, need_first);
                        need_second = select(parallel, first == below ? on_above : on_below, need_second);
                        first_t0 = select(parallel, t0, first_t0);
                        first_t1 = select(parallel, t1, first_t1);
                        second_t0 = select(parallel, t0, second_t0);
                        second_t1 = select(parallel, t1, second_t1);
                    }
                } else {
                    need_first = lanes & (t0 <= near_end);
                    need_second = lanes & (far_start <= t1);
                }
                if (need_first.any()) {
                    if (need_second.any()) stack[top++] = {second, second_t0, second_t1, need_second};
                    current = first;
                    t0 = first_t0;
                    t1 = first_t1;
                    lanes = need_first;
                    continue;
                }
                if (need_second.any()) {
                    current = second;
                    t0 = second_t0;
                    t1 = second_t1;
                    lanes = need_second;
                    continue;
                }
            }
        } else if (lane_bits != 0) {
            for (std::uint32_t i = node.first_ref(), end = i + node.ref_count(); i < end; ++i) {
                const int testing = lanes.bits();
                if (mailbox.seen(kd.refs[i], testing)) continue;
                const LeafTriangle& tri = kd.tris[kd.refs[i]];
                if (!(testing & (testing - 1))) {
                    // One lane left here: the scalar test does its lane's arithmetic cheaper
                    // (two scalar tests already cost more than one packet test).
                    ++tri_tests;
                    const int lane = first_lane(testing);
                    if (!lane_hits_triangle<kQuery>(p, lane, tri, best)) continue;
                    if constexpr (kQuery == Query::Any) {
                        const vbool4 hit = vbool4::from_bits(testing);
                        occluded = occluded | hit;
                        active = andnot(active, hit);
                        lanes = lanes & active;
                        if (lanes.none()) break;
                    }
                    continue;
                }
                tri_tests += kPacketWidth;
                PacketTriangleHit th;
                const vbool4 hit = intersect_triangle_packet(p, tri, lanes, best.cull, th);
                if (hit.none()) continue;
                if constexpr (kQuery == Query::Any) {
                    occluded = occluded | hit;
                    active = andnot(active, hit);
                    lanes = lanes & active;
                    if (lanes.none()) break;
                } else {
                    merge_packet_hits(p, hit, th, tri.prim, best);
                }
            }
        }
        // Pop the nearest pending subtree that some lane can still reach before its culling
        // distance (any hit: some lane still searching; its interval lies below the cull).
        if constexpr (kQuery == Query::Any) {
            while (top > 0 && (stack[top - 1].lanes & active).none()) --top;
        } else {
            while (top > 0 && (stack[top - 1].lanes & (stack[top - 1].t0 <= best.cull)).none()) --top;
        }
        if (top == 0) break;
        --top;
        current = stack[top].node;
        t0 = stack[top].t0;
        t1 = stack[top].t1;
        lanes = stack[top].lanes;
        if constexpr (kQuery == Query::Any) {
            lanes = lanes & active;
        } else {
            t1 = vmin(t1, best.cull);
            lanes = lanes & (t0 <= t1);
        }
    }
}

// Traverses the lanes in `subset`, whatever their direction signs.
template <Query kQuery>
void trace_kd_subset(const KdTree& kd, const RayPacket4& p, vbool4 subset, PacketHits& best, vbool4& occluded,
                     vbool4& active, TraceStats& stats) {
    vfloat4 t0, t1;
    ++stats.box_tests;
    const vbool4 lanes = subset & clip_packet_to_box(kd.bounds, p, t0, t1);
    if (lanes.none()) return;
    // Per axis: the child order (that of most lanes; the others get their own intervals
    // right, only their early exit suffers), and whether any lane is parallel to the planes.
    const int lane_count = __builtin_popcount(static_cast<unsigned>(lanes.bits()));
    PacketAxes axes;
    bool mixed = false;
    const vfloat4 zero(0.0f);
    for (int a = 0; a < 3; ++a) {
        const int negative = __builtin_popcount(static_cast<unsigned>((lanes & p.negative[a]).bits()));
        axes.positive[a] = 2 * negative <= lane_count;
        const vbool4 parallel = lanes & (p.dir[a] == zero);
        axes.any_parallel[a] = parallel.any();
        axes.swapped[a] =
            andnot(axes.positive[a] ? lanes & p.negative[a] : andnot(lanes, p.negative[a]), parallel);
        axes.axis_reach[a] = vabs(p.org[a] * p.inv_dir[a]);
        axes.toward_below[a] = andnot(lanes & p.negative[a], parallel);
        axes.toward_above[a] = andnot(andnot(lanes, p.negative[a]), parallel);
        axes.org_ref[a] = p.org[a][first_lane(lanes.bits())];
        mixed = mixed || axes.any_parallel[a] || axes.swapped[a].any();
    }
    std::uint64_t steps = 0, tri_tests = 0;  // counted locally, added to stats once
    if (mixed) {
        traverse_kd_packet<kQuery, true>(kd, p, lanes, t0, t1, axes, best, occluded, active, steps, tri_tests);
    } else {
        traverse_kd_packet<kQuery, false>(kd, p, lanes, t0, t1, axes, best, occluded, active, steps, tri_tests);
    }
    stats.box_tests += steps;
    stats.tri_tests += tri_tests;
}

// Traces one lane with the single-ray kernel and stores its answer in the packet result.
template <Query kQuery>
void trace_kd_lane(const KdTree& kd, const RayPacket4& p, int lane, PacketHits& best, vbool4& occluded,
                   TraceStats& stats) {
    const Ray ray{{p.org[0][lane], p.org[1][lane], p.org[2][lane]},
                  {p.dir[0][lane], p.dir[1][lane], p.dir[2][lane]},
                  p.tmin[lane],
                  p.tmax[lane]};
    Hit hit;
    --stats.rays;  // the packet already counted this ray
    if (!trace_kd_single<kQuery>(kd, ray, hit, stats)) return;
    const vbool4 mask = vbool4::from_bits(1 << lane);
    if constexpr (kQuery == Query::Any) {
        occluded = occluded | mask;
    } else {
        best.t = select(mask, vfloat4(hit.t), best.t);
        best.u = select(mask, vfloat4(hit.u), best.u);
        best.v = select(mask, vfloat4(hit.v), best.v);
        best.prim[lane] = hit.prim;
    }
}

}  // namespace detail

// `best` must have been started with begin_packet_search().
template <Query kQuery>
void trace_kd_packet(const KdTree& kd, const RayPacket4& packet, PacketHits& best, vbool4& occluded,
                     TraceStats& stats) {
    if (kd.tris.empty() || packet.valid.none()) return;
    stats.rays += static_cast<std::uint64_t>(__builtin_popcount(static_cast<unsigned>(packet.valid.bits())));
    const int valid = packet.valid.bits();
    if (valid & (valid - 1)) {
        vbool4 active = packet.valid;
        detail::trace_kd_subset<kQuery>(kd, packet, packet.valid, best, occluded, active, stats);
    } else {
        // A lone valid lane: the scalar kernel does the same work cheaper.
        detail::trace_kd_lane<kQuery>(kd, packet, first_lane(valid), best, occluded, stats);
    }
}

TANDEM_ISA_END
}  // namespace tandem
