// The robust slab test of slab.h for a packet (2x2 or wide, packet.h) against one box.
#pragma once

#include "../simd/isa.h"

#include "../accel/bvh_node.h"
#include "../core/float_bounds.h"
#include "../simd/vfloat4.h"
#include "packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

// Lane-wise widen_far() (core/float_bounds.h), for any packet width.
template <class VF>
    requires(VF::kWidth > 1)
inline VF widen_far(VF t) {
    return t * select(t >= VF(0.0f), VF(kSlabFarScale), VF(kSlabFarScaleNegative));
}

// Lane-wise slab_interval() (slab.h): entry and exit distances through a box, clipped to
// [tmin, tmax], and the lanes whose interval is non-empty. Always inlined: the bundle
// kernels call it in their innermost loops, where the compiler's size limits stopped
// inlining it as the packet kernels inlined beside it grew (a call per packet and leaf).
// kOneOctant: the packet heads into one octant (RayPacket::one_octant), so each axis' near
// and far planes are chosen once for all lanes instead of by a select per lane; every
// valid lane computes bit for bit the same distances.
template <bool kOneOctant = false, class VF>
[[gnu::always_inline]] inline typename VF::Mask slab_interval_packet(const float lower[3], const float upper[3],
                                                                     const RayPacket<VF>& p, VF tmin, VF tmax, VF& t0,
                                                                     VF& t1) {
    VF t_near = tmin;
    VF t_far = tmax;
    for (int a = 0; a < 3; ++a) {
        VF near_plane, far_plane;
        if constexpr (kOneOctant) {
            const bool negative = p.octant_negative[a];
            near_plane = VF(negative ? upper[a] : lower[a]);
            far_plane = VF(negative ? lower[a] : upper[a]);
        } else {
            const VF lo(lower[a]);
            const VF hi(upper[a]);
            near_plane = select(p.negative[a], hi, lo);
            far_plane = select(p.negative[a], lo, hi);
        }
        const VF ta = (near_plane - p.org[a]) * p.inv_dir[a];
        const VF tb = (far_plane - p.org[a]) * p.inv_dir[a];
        t_near = select(ta > t_near, ta, t_near);  // NaN (0 * inf) slab distances are ignored
        t_far = select(tb < t_far, tb, t_far);
    }
    t0 = t_near;
    t1 = widen_far(t_far);
    return t0 <= t1;
}

// Lanes whose ray overlaps the box on [tmin, tmax]; `t_entry` gets each lane's entry
// distance. kOneOctant: the packet is known to head into one octant.
template <bool kOneOctant = false, class VF>
inline typename VF::Mask slab_test_packet(const float lower[3], const float upper[3], const RayPacket<VF>& p, VF tmax,
                                          VF& t_entry) {
    VF t_exit;
    return slab_interval_packet<kOneOctant>(lower, upper, p, p.tmin, tmax, t_entry, t_exit);
}

template <bool kOneOctant = false, class VF>
inline typename VF::Mask slab_test_packet(const BvhNode& node, const RayPacket<VF>& p, VF tmax, VF& t_entry) {
    return slab_test_packet<kOneOctant>(node.lower, node.upper, p, tmax, t_entry);
}

TANDEM_ISA_END
}  // namespace tandem
