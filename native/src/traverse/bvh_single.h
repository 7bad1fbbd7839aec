// Single-ray BVH traversal: ordered (near child first) with a stack of entry distances,
// closest-hit or any-hit.
//
// Closest hit is the smallest (t, primitive id) pair: of two triangles hit at exactly the
// same distance (a shared edge, coincident duplicates) the lower id wins, so the answer
// does not depend on traversal order and every mode (single, packet, bundle) returns the
// same primitive.
#pragma once

#include "../simd/isa.h"

#include <algorithm>
#include <array>

#include "../accel/bvh_build.h"
#include "../accel/bvh_node.h"
#include "../accel/stats.h"
#include "../core/ray.h"
#include "../core/triangle.h"
#include "query.h"
#include "slab.h"

namespace tandem {
TANDEM_ISA_BEGIN

template <Query kQuery>
bool trace_bvh_single(const Bvh& bvh, const Ray& ray, Hit& hit, TraceStats& stats) {
    if (bvh.tris.empty() || !ray_is_valid(ray)) return false;
    ++stats.rays;
    const SlabRay slab(ray);
    const RayShear shear(ray.dir);
    const BvhNode* nodes = bvh.nodes.data();
    const Vec3f abs_dir = vabs(ray.dir);
    const Vec3f abs_org = vabs(ray.origin);
    // Same operations as RayPacket4::reach, so both kernels cull at the same distance.
    const float reach = std::max(std::max(abs_org.x, abs_org.y), abs_org.z) /
                        std::max(std::max(abs_dir.x, abs_dir.y), abs_dir.z);
    float tmax = ray.tmax;  // culling distance: the ray's tmax, then just beyond the best hit
    bool found = false;

    struct Entry {
        std::uint32_t node;
        float t_entry;
    };
    std::array<Entry, kBvhMaxDepth + 1> stack;
    int top = 0;

    float t_root;
    ++stats.box_tests;
    if (!slab_test(nodes[0], slab, ray.tmin, tmax, t_root)) return false;
    std::uint32_t current = 0;

    while (true) {
        const BvhNode& node = nodes[current];
        bool descended = false;
        if (node.is_leaf()) {
            for (std::uint32_t i = node.first, end = node.first + node.count; i < end; ++i) {
                const LeafTriangle& tri = bvh.tris[i];
                ++stats.tri_tests;
                TriangleHit th;
                if (intersect_triangle(ray.origin, shear, tri.p0, tri.p1, tri.p2, ray.tmin, tmax, th) &&
                    improves_closest(found, hit, th.t, tri.prim)) {
                    found = true;
                    hit = {th.t, th.u, th.v, static_cast<std::int32_t>(tri.prim)};
                    if constexpr (kQuery == Query::Any) return true;
                    const float slack_end = th.t + kTieSlack * (th.t + reach);
                    tmax = slack_end < ray.tmax ? slack_end : ray.tmax;
                }
            }
        } else {
            const std::uint32_t left = node.first;
            float t_left, t_right;
            stats.box_tests += 2;
            const bool hit_left = slab_test(nodes[left], slab, ray.tmin, tmax, t_left);
            const bool hit_right = slab_test(nodes[left + 1], slab, ray.tmin, tmax, t_right);
            if (hit_left && hit_right) {
                const bool left_first = t_left <= t_right;
                stack[top++] = left_first ? Entry{left + 1, t_right} : Entry{left, t_left};
                current = left_first ? left : left + 1;
                descended = true;
            } else if (hit_left || hit_right) {
                current = hit_left ? left : left + 1;
                descended = true;
            }
        }
        if (descended) continue;
        // Pop the nearest pending subtree that can still hold a closer hit.
        while (top > 0 && stack[top - 1].t_entry > tmax) --top;
        if (top == 0) break;
        current = stack[--top].node;
    }
    return found;
}

TANDEM_ISA_END
}  // namespace tandem
