// The robust slab test of slab.h for a 2x2 packet against one box.
#pragma once

#include "../simd/isa.h"

#include "../accel/bvh_node.h"
#include "../core/float_bounds.h"
#include "../simd/vfloat4.h"
#include "packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

// Lane-wise widen_far() (core/float_bounds.h).
inline vfloat4 widen_far(vfloat4 t) {
    return t * select(t >= vfloat4(0.0f), vfloat4(kSlabFarScale), vfloat4(kSlabFarScaleNegative));
}

// Lane-wise slab_interval() (slab.h): entry and exit distances through a box, clipped to
// [tmin, tmax], and the lanes whose interval is non-empty. Always inlined: the bundle
// kernels call it in their innermost loops, where the compiler's size limits stopped
// inlining it as the packet kernels inlined beside it grew (a call per packet and leaf).
[[gnu::always_inline]] inline vbool4 slab_interval_packet(const float lower[3], const float upper[3], const RayPacket4& p, vfloat4 tmin,
                                   vfloat4 tmax, vfloat4& t0, vfloat4& t1) {
    vfloat4 t_near = tmin;
    vfloat4 t_far = tmax;
    for (int a = 0; a < 3; ++a) {
        const vfloat4 lo(lower[a]);
        const vfloat4 hi(upper[a]);
        const vfloat4 near_plane = select(p.negative[a], hi, lo);
        const vfloat4 far_plane = select(p.negative[a], lo, hi);
        const vfloat4 ta = (near_plane - p.org[a]) * p.inv_dir[a];
        const vfloat4 tb = (far_plane - p.org[a]) * p.inv_dir[a];
        t_near = select(ta > t_near, ta, t_near);  // NaN (0 * inf) slab distances are ignored
        t_far = select(tb < t_far, tb, t_far);
    }
    t0 = t_near;
    t1 = widen_far(t_far);
    return t0 <= t1;
}

// Lanes whose ray overlaps the box on [tmin, tmax]; `t_entry` gets each lane's entry distance.
inline vbool4 slab_test_packet(const float lower[3], const float upper[3], const RayPacket4& p, vfloat4 tmax,
                               vfloat4& t_entry) {
    vfloat4 t_exit;
    return slab_interval_packet(lower, upper, p, p.tmin, tmax, t_entry, t_exit);
}

inline vbool4 slab_test_packet(const BvhNode& node, const RayPacket4& p, vfloat4 tmax, vfloat4& t_entry) {
    return slab_test_packet(node.lower, node.upper, p, tmax, t_entry);
}

TANDEM_ISA_END
}  // namespace tandem
