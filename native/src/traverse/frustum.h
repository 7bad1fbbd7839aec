// Interval-arithmetic frustum of a ray bundle (Boulos, Wald, Shirley 2006; Wald, Boulos,
// Shirley 2007): the ranges of the bundle's origins and reciprocal directions per axis.
// It bounds, for any box, the entry and exit distances of every ray in the bundle, so a
// box the frustum misses is missed by each ray. It needs one direction sign per axis and
// finite reciprocals; other bundles are traced packet by packet.
#pragma once

#include "../simd/isa.h"

#include <cmath>

#include "../core/bbox.h"
#include "../core/float_bounds.h"
#include "../core/ray.h"
#include "../simd/vfloat4.h"
#include "packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

struct IntervalFrustum {
    bool valid = false;
    bool negative[3] = {false, false, false};
    float org_lo[3], org_hi[3];
    float rcp_lo[3], rcp_hi[3];
    float tmin = kInfinity;

    // Gathers the bounds over the active lanes of `count` packets.
    IntervalFrustum(const RayPacket4* packets, const vbool4* active, int count) {
        const vfloat4 pos_inf(kInfinity), neg_inf(-kInfinity);
        vfloat4 o_lo[3] = {pos_inf, pos_inf, pos_inf}, o_hi[3] = {neg_inf, neg_inf, neg_inf};
        vfloat4 r_lo[3] = {pos_inf, pos_inf, pos_inf}, r_hi[3] = {neg_inf, neg_inf, neg_inf};
        vfloat4 t_lo = pos_inf;
        int negative_bits[3] = {0, 0, 0};
        int any_active = 0;
        for (int p = 0; p < count; ++p) {
            const vbool4 on = active[p];
            any_active |= on.bits();
            for (int a = 0; a < 3; ++a) {
                const vfloat4 r = packets[p].inv_dir[a];
                // A zero direction component (infinite reciprocal) has no interval bound.
                if ((on & (vabs(r) == pos_inf)).any()) return;
                o_lo[a] = vmin(o_lo[a], select(on, packets[p].org[a], pos_inf));
                o_hi[a] = vmax(o_hi[a], select(on, packets[p].org[a], neg_inf));
                r_lo[a] = vmin(r_lo[a], select(on, r, pos_inf));
                r_hi[a] = vmax(r_hi[a], select(on, r, neg_inf));
                negative_bits[a] |= (on & packets[p].negative[a]).bits() ? 1 : 0;
                negative_bits[a] |= andnot(on, packets[p].negative[a]).bits() ? 2 : 0;
            }
            t_lo = vmin(t_lo, select(on, packets[p].tmin, pos_inf));
        }
        if (!any_active) return;
        for (int a = 0; a < 3; ++a) {
            if (negative_bits[a] == 3) return;  // mixed direction signs on this axis
            negative[a] = negative_bits[a] == 1;
            org_lo[a] = reduce_min(o_lo[a]);
            org_hi[a] = reduce_max(o_hi[a]);
            rcp_lo[a] = reduce_min(r_lo[a]);
            rcp_hi[a] = reduce_max(r_hi[a]);
        }
        tmin = reduce_min(t_lo);
        valid = true;
    }

    bool may_hit(const BBox& box, float tmax) const {
        const float lower[3] = {box.lower.x, box.lower.y, box.lower.z};
        const float upper[3] = {box.upper.x, box.upper.y, box.upper.z};
        return may_hit(lower, upper, tmax);
    }

    // False only if no ray of the bundle overlaps the box on [tmin, tmax]. Every bound is
    // computed with the per-ray slab test's operations on extreme operands, and rounding is
    // monotonic, so it brackets what the per-ray test computes for each ray.
    bool may_hit(const float lower[3], const float upper[3], float tmax) const {
        float t_near = tmin;
        float t_far = tmax;
        for (int a = 0; a < 3; ++a) {
            float entry, exit;
            if (!negative[a]) {
                const float x_near = lower[a] - org_hi[a];  // smallest (lower - o)
                const float x_far = upper[a] - org_lo[a];   // largest (upper - o)
                entry = x_near * (x_near >= 0.0f ? rcp_lo[a] : rcp_hi[a]);
                exit = x_far * (x_far >= 0.0f ? rcp_hi[a] : rcp_lo[a]);
            } else {
                const float x_near = upper[a] - org_lo[a];  // largest (upper - o)
                const float x_far = lower[a] - org_hi[a];   // smallest (lower - o)
                entry = x_near * (x_near >= 0.0f ? rcp_lo[a] : rcp_hi[a]);
                exit = x_far * (x_far < 0.0f ? rcp_lo[a] : rcp_hi[a]);
            }
            t_near = entry > t_near ? entry : t_near;
            t_far = exit < t_far ? exit : t_far;
        }
        return t_near <= widen_far(t_far);
    }
};

TANDEM_ISA_END
}  // namespace tandem
