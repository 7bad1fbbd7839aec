// Robust ray/box slab test shared by every BVH kernel.
#pragma once

#include "../simd/isa.h"

#include <cmath>

#include "../accel/bvh_node.h"
#include "../core/float_bounds.h"
#include "../core/ray.h"
#include "../core/vec.h"

namespace tandem {
TANDEM_ISA_BEGIN

// Per-ray data for box tests: reciprocal direction and which box side is entered first.
// A zero direction component gives an infinite reciprocal of the same sign, which the
// NaN-aware min/max below handle (a ray in a slab plane with zero slope is inside it).
struct SlabRay {
    Vec3f origin;
    Vec3f inv_dir;
    bool negative[3];

    explicit SlabRay(const Ray& r) : origin(r.origin) {
        for (int a = 0; a < 3; ++a) {
            inv_dir[a] = 1.0f / r.dir[a];
            negative[a] = std::signbit(inv_dir[a]);
        }
    }
};

// Entry and exit distances of the ray through a box, clipped to [tmin, tmax]; returns
// whether the interval is non-empty. The exit is widened by 2*gamma(3) (Ize 2013;
// widen_far) so rounding never rejects a box the exact ray touches. Comparisons are
// written so that a NaN slab distance (0 * inf, origin exactly on a face with zero slope)
// is ignored. Used by the BVH node test and the kd-tree's scene-box clip alike.
inline bool slab_interval(const float lower[3], const float upper[3], const SlabRay& ray, float tmin, float tmax,
                          float& t0, float& t1) {
    float t_near = tmin;
    float t_far = tmax;
    for (int a = 0; a < 3; ++a) {
        const float near_plane = ray.negative[a] ? upper[a] : lower[a];
        const float far_plane = ray.negative[a] ? lower[a] : upper[a];
        const float ta = (near_plane - ray.origin[a]) * ray.inv_dir[a];
        const float tb = (far_plane - ray.origin[a]) * ray.inv_dir[a];
        t_near = ta > t_near ? ta : t_near;
        t_far = tb < t_far ? tb : t_far;
    }
    t0 = t_near;
    t1 = widen_far(t_far);
    return t0 <= t1;
}

// Whether the ray overlaps the node's box on [tmin, tmax]; `t_entry` gets the entry distance.
inline bool slab_test(const BvhNode& node, const SlabRay& ray, float tmin, float tmax, float& t_entry) {
    float t_exit;
    return slab_interval(node.lower, node.upper, ray, tmin, tmax, t_entry, t_exit);
}

TANDEM_ISA_END
}  // namespace tandem
