// Single-ray kd-tree ("BSP") traversal: front to back through the split planes, with
// ordered early exit, closest-hit or any-hit. A triangle that spans several leaves is
// referenced by each; a small mailbox of the triangles tested last skips the repeats
// (the answer cannot change: the same ray against the same triangle gives the same t).
//
// Robustness: each child is entered with the ray interval it covers, widened by a slack
// of kTieSlack * (|t_split| + |o / d|) around the split distance, so a triangle hit
// within rounding of a split plane is found from either side; a ray with a zero
// direction component lies on one side of a parallel plane, or in it, in which case both
// children are visited. Hits are accepted anywhere in [tmin, tmax] (not only inside the
// current leaf's interval), and the traversal ends when every pending subtree starts
// beyond the culling distance — the same candidates and the same (t, primitive id) rule
// as the BVH kernels, hence the same answers.
#pragma once

#include "../simd/isa.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "../accel/kd_node.h"
#include "../accel/stats.h"
#include "../core/float_bounds.h"
#include "../core/ray.h"
#include "../core/triangle.h"
#include "pending_prefetch.h"
#include "query.h"
#include "slab.h"

namespace tandem {
TANDEM_ISA_BEGIN

// The last few triangles a ray (or packet) tested. 8 entries: big triangles are repeated in
// the leaves a ray crosses one after another, so a short memory catches nearly all repeats.
struct Mailbox {
    static constexpr int kSize = 8;  // a power of two
    std::uint32_t prims[kSize] = {~0u, ~0u, ~0u, ~0u, ~0u, ~0u, ~0u, ~0u};
    int next = 0;

    // True if `prim` was tested already; otherwise records it and returns false.
    bool seen(std::uint32_t prim) {
        for (std::uint32_t p : prims) {
            if (p == prim) return true;
        }
        prims[next] = prim;
        next = (next + 1) & (kSize - 1);
        return false;
    }
};

namespace detail {

// kParallel: the ray has a zero direction component, so a node's plane may be parallel
// to it (most rays have none, and their loop goes without the test).
template <Query kQuery, bool kParallel>
bool trace_kd_single_ray(const KdTree& kd, const Ray& ray, Hit& hit, TraceStats& stats) {
    const SlabRay slab(ray);
    // Per-axis ray data in arrays: indexing a Vec3f by the node's axis is a chain of
    // comparisons, which the branch predictor cannot follow from node to node.
    float org[3], inv_dir[3], axis_reach[3];
    bool parallel[3], positive[3];
    for (int a = 0; a < 3; ++a) {
        org[a] = ray.origin[a];
        inv_dir[a] = slab.inv_dir[a];
        axis_reach[a] = std::fabs(ray.origin[a] * slab.inv_dir[a]);
        parallel[a] = ray.dir[a] == 0.0f;
        positive[a] = ray.dir[a] > 0.0f;
    }
    const RayShear shear(ray.dir);
    const Vec3f abs_dir = vabs(ray.dir);
    const Vec3f abs_org = vabs(ray.origin);
    const float reach = std::max(std::max(abs_org.x, abs_org.y), abs_org.z) /
                        std::max(std::max(abs_dir.x, abs_dir.y), abs_dir.z);

    float t0, t1;
    ++stats.box_tests;
    const float lower[3] = {kd.bounds.lower.x, kd.bounds.lower.y, kd.bounds.lower.z};
    const float upper[3] = {kd.bounds.upper.x, kd.bounds.upper.y, kd.bounds.upper.z};
    if (!slab_interval(lower, upper, slab, ray.tmin, ray.tmax, t0, t1)) return false;

    float cull = ray.tmax;  // the ray's tmax, then just beyond the best hit (query.h)
    bool found = false;
    struct Entry {
        std::uint32_t node;
        float t0, t1;
    };
    std::array<Entry, kKdMaxDepth + 1> stack;
    int top = 0;
    std::uint32_t current = 0;
    Mailbox mailbox;

    // Every interval entered below is non-empty and ends before the culling distance: the
    // root's is clipped here, a child's is a part of its parent's (a child is entered only
    // if its part is non-empty, NaN limits keeping the whole), and the cull shrinks only in
    // leaves, after which a popped interval is clipped again. So no node needs the check.
    t1 = t1 < cull ? t1 : cull;
    if (!(t0 <= t1)) return false;
    while (true) {
        const KdNode& node = kd.nodes[current];
        if (!node.is_leaf()) {
            ++stats.box_tests;
            const int a = node.axis();
            const float split = node.split();
            const std::uint32_t below = node.below_child();
            if (kParallel && parallel[a]) {
                // Parallel to the plane: on one side, or in it (then both children).
                if (org[a] == split) stack[top++] = {below + 1, t0, t1};
                current = org[a] <= split ? below : below + 1;
                continue;
            }
            const float t_split = (split - org[a]) * inv_dir[a];
            const float slack = kTieSlack * (std::fabs(t_split) + axis_reach[a]);
            // The child the ray enters first is the one on the origin's side.
            const std::uint32_t first = positive[a] ? below : below + 1;
            const std::uint32_t second = positive[a] ? below + 1 : below;
            // With t0 <= t1 (checked above), t0 <= min(t1, near_limit) is !(near_limit < t0)
            // and max(t0, far_limit) <= t1 is !(far_limit > t1); written so, no branch waits
            // on a min or max, and a NaN limit still visits the child, as min/max would.
            const float near_limit = t_split + slack;
            const float far_limit = t_split - slack;
            const bool need_first = !(near_limit < t0);
            const bool need_second = !(far_limit > t1);
            if (need_first) {
                if (need_second) {
                    if constexpr (kQuery == Query::Any) prefetch_pending_subtree(kd, second);
                    stack[top++] = {second, std::max(t0, far_limit), t1};
                }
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
                if (mailbox.seen(kd.refs[i])) continue;
                const LeafTriangle& tri = kd.tris[kd.refs[i]];
                ++stats.tri_tests;
                TriangleHit th;
                if (intersect_triangle(ray.origin, shear, tri.p0, tri.p1, tri.p2, ray.tmin, cull, th) &&
                    improves_closest(found, hit, th.t, tri.prim)) {
                    found = true;
                    hit = {th.t, th.u, th.v, static_cast<std::int32_t>(tri.prim)};
                    if constexpr (kQuery == Query::Any) return true;
                    const float slack_end = th.t + kTieSlack * (th.t + reach);
                    cull = slack_end < ray.tmax ? slack_end : ray.tmax;
                }
            }
        }
        // Pop the nearest pending subtree that can still hold a candidate.
        while (top > 0 && stack[top - 1].t0 > cull) --top;
        if (top == 0) break;
        --top;
        current = stack[top].node;
        t0 = stack[top].t0;
        t1 = stack[top].t1 < cull ? stack[top].t1 : cull;
    }
    return found;
}

}  // namespace detail

// Counting convention: one box test per interior node visited (a split-plane step) plus
// one for the root box; one triangle test per reference tested.
template <Query kQuery>
bool trace_kd_single(const KdTree& kd, const Ray& ray, Hit& hit, TraceStats& stats) {
    if (kd.tris.empty() || !ray_is_valid(ray)) return false;
    ++stats.rays;
    if (ray.dir.x == 0.0f || ray.dir.y == 0.0f || ray.dir.z == 0.0f)
        return detail::trace_kd_single_ray<kQuery, true>(kd, ray, hit, stats);
    return detail::trace_kd_single_ray<kQuery, false>(kd, ray, hit, stats);
}

TANDEM_ISA_END
}  // namespace tandem
