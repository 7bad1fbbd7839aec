// The watertight ray/triangle test of core/triangle.h for a packet (2x2 or wide,
// packet.h) against one triangle. Each lane performs exactly the scalar test's operations
// in the same order, so a lane's answer is bit for bit the single-ray answer.
#pragma once

#include "../simd/isa.h"

#include "../accel/bvh_node.h"
#include "../simd/vfloat4.h"
#include "packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

template <class VF>
struct PacketTriangleHitOf {
    VF t, u, v;
};

using PacketTriangleHit = PacketTriangleHitOf<vfloat4>;

// Returns the lanes of `active` that hit the triangle with tmin <= t <= tmax. Always
// inlined: as a call (the compiler's choice once it grew), each leaf triangle's test wrote
// its three results to memory for the caller to read back (measured inlined, 16-ray
// packets: AO rays 1.04-1.09x as fast, shadow rays 1.02-1.05x; BSP bundles' primary rays 1.07x).
template <class VF>
[[gnu::always_inline]] inline typename VF::Mask intersect_triangle_packet(const RayPacket<VF>& p,
                                                                         const LeafTriangle& tri,
                                                                         typename VF::Mask active, VF tmax,
                                                                         PacketTriangleHitOf<VF>& out) {
    using VB = typename VF::Mask;
    constexpr int kWidth = VF::kWidth;
    VF a[3], b[3], c[3];
    for (int k = 0; k < 3; ++k) {
        a[k] = VF(tri.p0[k]) - p.org[k];
        b[k] = VF(tri.p1[k]) - p.org[k];
        c[k] = VF(tri.p2[k]) - p.org[k];
    }
    VF akx, aky, akz, bkx, bky, bkz, ckx, cky, ckz;
    if (p.uniform_shear) {
        const int first = active.any() ? first_lane(active.bits()) : 0;
        const int kx = p.kx[first], ky = p.ky[first], kz = p.kz[first];
        akx = a[kx]; aky = a[ky]; akz = a[kz];
        bkx = b[kx]; bky = b[ky]; bkz = b[kz];
        ckx = c[kx]; cky = c[ky]; ckz = c[kz];
    } else {
        akx = RayPacket<VF>::pick(p.kx_is, a); aky = RayPacket<VF>::pick(p.ky_is, a); akz = RayPacket<VF>::pick(p.kz_is, a);
        bkx = RayPacket<VF>::pick(p.kx_is, b); bky = RayPacket<VF>::pick(p.ky_is, b); bkz = RayPacket<VF>::pick(p.kz_is, b);
        ckx = RayPacket<VF>::pick(p.kx_is, c); cky = RayPacket<VF>::pick(p.ky_is, c); ckz = RayPacket<VF>::pick(p.kz_is, c);
    }
    const VF ax = akx - p.sx * akz;
    const VF ay = aky - p.sy * akz;
    const VF bx = bkx - p.sx * bkz;
    const VF by = bky - p.sy * bkz;
    const VF cx = ckx - p.sx * ckz;
    const VF cy = cky - p.sy * ckz;

    VF eu = cx * by - cy * bx;
    VF ev = ax * cy - ay * cx;
    VF ew = bx * ay - by * ax;

    const VF zero(0.0f);
    const VB on_edge = active & ((eu == zero) | (ev == zero) | (ew == zero));
    if (on_edge.any()) {
        // Same double-precision re-evaluation as the scalar test, lane by lane.
        float u4[kWidth], v4[kWidth], w4[kWidth];
        eu.store(u4);
        ev.store(v4);
        ew.store(w4);
        for (int i = 0; i < kWidth; ++i) {
            if (!on_edge[i]) continue;
            const double dax = ax[i], day = ay[i], dbx = bx[i], dby = by[i], dcx = cx[i], dcy = cy[i];
            u4[i] = static_cast<float>(dcx * dby - dcy * dbx);
            v4[i] = static_cast<float>(dax * dcy - day * dcx);
            w4[i] = static_cast<float>(dbx * day - dby * dax);
        }
        eu = VF::load(u4);
        ev = VF::load(v4);
        ew = VF::load(w4);
    }

    const VB any_negative = (eu < zero) | (ev < zero) | (ew < zero);
    const VB any_positive = (eu > zero) | (ev > zero) | (ew > zero);
    VB hit = andnot(active, any_negative & any_positive);
    const VF det = eu + ev + ew;
    hit = andnot(hit, det == zero);
    if (hit.none()) return hit;

    const VF az = p.sz * akz;
    const VF bz = p.sz * bkz;
    const VF cz = p.sz * ckz;
    const VF scaled_t = eu * az + ev * bz + ew * cz;
    const VF inv_det = VF(1.0f) / det;
    const VF t = scaled_t * inv_det;
    hit = hit & (t >= p.tmin) & (t <= tmax);  // ordered compares: NaN lanes drop out
    const VB check_front = hit & (p.tmin >= zero);
    if (check_front.any()) {
        // Same error bound as the scalar test (core/triangle.h), lane by lane.
        const auto max3 = [](VF x, VF y, VF z) { return vmax(vmax(vabs(x), vabs(y)), vabs(z)); };
        const VF error = triangle_t_error(max3(ax, bx, cx), max3(ay, by, cy), max3(az, bz, cz),
                                               max3(eu, ev, ew), vabs(inv_det));
        hit = andnot(hit, andnot(check_front, t > error));
    }
    out.t = t;
    out.u = ev * inv_det;
    out.v = ew * inv_det;
    return hit;
}

TANDEM_ISA_END
}  // namespace tandem
