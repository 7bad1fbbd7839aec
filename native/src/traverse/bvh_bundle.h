// BVH traversal of a ray bundle (8x8 by default: 16 SIMD packets of 2x2 rays; up to 16x16) that descend the tree
// together (Wald, Boulos, Shirley 2007, "Ray Tracing Deformable Scenes using Dynamic
// Bounding Volume Hierarchies"), with the paper's three node tests:
//   Quick Entry — the first still-active packet hits the box: enter at once;
//   Quick Exit  — otherwise the bundle's interval frustum misses the box: skip it;
//   First Entry — otherwise find the first packet that hits and enter from it, so the
//                 packets before it are skipped in the whole subtree.
// In leaves each triangle is first shaft-culled against the frustum, then intersected
// with the packets (from the first active one) that overlap the leaf box.
// Bundles without a valid frustum (mixed direction signs, zero direction components) are
// traced packet by packet; answers never depend on the rays being coherent.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>

#include "../accel/bvh_build.h"
#include "../accel/bvh_node.h"
#include "../accel/stats.h"
#include "bvh_packet.h"
#include "frustum.h"
#include "hit_update.h"
#include "packet.h"
#include "query.h"
#include "slab_packet.h"
#include "triangle_packet.h"

namespace tandem {

constexpr int kBundlePackets = 16;  // 8x8 rays as 4x4 packets of 2x2: the paper's bundle
constexpr int kBundleRays = kBundlePackets * kPacketWidth;
// The widest bundle a kernel takes: 16x16 rays (64 packets), the largest size of the
// paper's Fig. 4, so benchmarks can show where wider bundles stop paying.
constexpr int kMaxBundlePackets = 64;

struct BundleResult {
    PacketHits hits[kMaxBundlePackets];
    vbool4 occluded[kMaxBundlePackets];
};

namespace detail {

// Starts every packet's search; returns how many packets have a valid lane.
inline int begin_bundle_search(const RayPacket4* packets, int count, BundleResult& result, vbool4* active) {
    int live = 0;
    for (int p = 0; p < count; ++p) {
        active[p] = packets[p].valid;
        begin_packet_search(packets[p], result.hits[p]);
        live += active[p].any() ? 1 : 0;
    }
    return live;
}

inline void count_bundle_rays(const vbool4* active, int count, TraceStats& stats) {
    for (int p = 0; p < count; ++p) {
        stats.rays += static_cast<std::uint64_t>(__builtin_popcount(static_cast<unsigned>(active[p].bits())));
    }
}

inline float bundle_tmax(const BundleResult& r, const vbool4* active, int count) {
    float m = -kInfinity;
    for (int p = 0; p < count; ++p) {
        if (active[p].any()) m = std::max(m, reduce_max(select(active[p], r.hits[p].cull, vfloat4(-kInfinity))));
    }
    return m;
}

// The box a triangle is shaft-culled with. The cull is an extra test the single-ray kernel
// never makes, so it must never reject a triangle that kernel would hit: a flat box's
// rounded slab distances can disagree with the triangle test's t by a few ulps, so the
// box is padded (by 2^-10 of its extent plus 2^-20 of its coordinates, both scale-free)
// and no distance bound is used.
inline BBox shaft_cull_box(const LeafTriangle& tri) {
    constexpr float kExtentPad = 1.0f / 1024.0f;
    constexpr float kCoordinatePad = 1.0f / 1048576.0f;
    const Vec3f lo = vmin(vmin(tri.p0, tri.p1), tri.p2);
    const Vec3f hi = vmax(vmax(tri.p0, tri.p1), tri.p2);
    const Vec3f pad = (hi - lo) * kExtentPad + vmax(vabs(lo), vabs(hi)) * kCoordinatePad;
    return {lo - pad, hi + pad};
}

}  // namespace detail

template <Query kQuery>
void trace_bvh_bundle(const Bvh& bvh, const RayPacket4* packets, int count, BundleResult& result,
                      TraceStats& stats) {
    vbool4 active[kMaxBundlePackets];
    const int live = detail::begin_bundle_search(packets, count, result, active);
    if (bvh.tris.empty() || live == 0) return;
    ++stats.bundles;

    const IntervalFrustum frustum(packets, active, count);
    if (!frustum.valid) {
        ++stats.bundle_fallbacks;
        for (int p = 0; p < count; ++p) {
            trace_bvh_packet<kQuery>(bvh, packets[p], result.hits[p], result.occluded[p], stats);
        }
        return;
    }
    detail::count_bundle_rays(active, count, stats);

    // Child order: the bundle's mean direction decides which child is nearer.
    Vec3f mean_dir{0, 0, 0};
    for (int p = 0; p < count; ++p) {
        for (int a = 0; a < 3; ++a) mean_dir[a] += reduce_max(select(active[p], packets[p].dir[a], vfloat4(0.0f))) +
                                                   reduce_min(select(active[p], packets[p].dir[a], vfloat4(0.0f)));
    }

    const BvhNode* nodes = bvh.nodes.data();
    float tmax_all = detail::bundle_tmax(result, active, count);

    struct Entry {
        std::uint32_t node;
        std::uint32_t first;  // first packet that may still hit this subtree
    };
    std::array<Entry, kBvhMaxDepth + 2> stack;
    int top = 0;
    int first_live = 0;
    while (!active[first_live].any()) ++first_live;
    stack[top++] = {0, static_cast<std::uint32_t>(first_live)};

    while (top > 0) {
        const Entry entry = stack[--top];
        const BvhNode& node = nodes[entry.node];
        int first = static_cast<int>(entry.first);
        while (first < count && !active[first].any()) ++first;
        if (first == count) continue;

        // Quick Entry, Quick Exit, First Entry.
        vfloat4 t_entry;
        ++stats.box_tests;
        if ((active[first] & slab_test_packet(node, packets[first], result.hits[first].cull, t_entry)).none()) {
            ++stats.frustum_tests;
            ++stats.box_tests;  // a frustum/node test is one box test for the whole bundle
            if (!frustum.may_hit(node.lower, node.upper, tmax_all)) continue;
            int p = first + 1;
            for (; p < count; ++p) {
                if (!active[p].any()) continue;
                ++stats.box_tests;
                if ((active[p] & slab_test_packet(node, packets[p], result.hits[p].cull, t_entry)).any()) break;
            }
            if (p == count) continue;
            first = p;
        }

        if (!node.is_leaf()) {
            const BvhNode& l = nodes[node.first];
            const BvhNode& r = nodes[node.first + 1];
            float toward_right = 0.0f;
            for (int a = 0; a < 3; ++a) toward_right += ((r.lower[a] + r.upper[a]) - (l.lower[a] + l.upper[a])) * mean_dir[a];
            const bool left_first = toward_right >= 0.0f;
            const auto near_child = left_first ? node.first : node.first + 1;
            const auto far_child = left_first ? node.first + 1 : node.first;
            stack[top++] = {far_child, static_cast<std::uint32_t>(first)};
            stack[top++] = {near_child, static_cast<std::uint32_t>(first)};
            continue;
        }

        // Leaf: shaft-cull the triangles against the frustum, then test the packets.
        std::uint32_t kept[kMaxLeafTriangles];
        int kept_count = 0;
        for (std::uint32_t i = node.first, end = node.first + node.count; i < end; ++i) {
            const LeafTriangle& tri = bvh.tris[i];
            ++stats.frustum_tests;
            if (frustum.may_hit(detail::shaft_cull_box(tri), kInfinity)) kept[kept_count++] = i;
        }
        if (kept_count == 0) continue;
        for (int p = first; p < count; ++p) {
            if (!active[p].any()) continue;
            ++stats.box_tests;
            const vbool4 in_leaf = active[p] & slab_test_packet(node, packets[p], result.hits[p].cull, t_entry);
            if (in_leaf.none()) continue;
            for (int k = 0; k < kept_count; ++k) {
                const LeafTriangle& tri = bvh.tris[kept[k]];
                stats.tri_tests += kPacketWidth;
                PacketTriangleHit th;
                const vbool4 lanes = kQuery == Query::Any ? active[p] & in_leaf : in_leaf;
                const vbool4 hit = intersect_triangle_packet(packets[p], tri, lanes, result.hits[p].cull, th);
                if (hit.none()) continue;
                if constexpr (kQuery == Query::Any) {
                    result.occluded[p] = result.occluded[p] | hit;
                    active[p] = andnot(active[p], hit);
                    if (active[p].none()) break;
                } else {
                    merge_packet_hits(packets[p], hit, th, tri.prim, result.hits[p]);
                }
            }
        }
        if constexpr (kQuery == Query::Any) {
            bool any_left = false;
            for (int p = 0; p < count; ++p) any_left = any_left || active[p].any();
            if (!any_left) return;
        } else {
            tmax_all = detail::bundle_tmax(result, active, count);
        }
    }
}

}  // namespace tandem
