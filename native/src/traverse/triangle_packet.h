// The watertight ray/triangle test of core/triangle.h for a 2x2 packet against one
// triangle. Each lane performs exactly the scalar test's operations in the same order,
// so a lane's answer is bit for bit the single-ray answer.
#pragma once

#include "../simd/isa.h"

#include "../accel/bvh_node.h"
#include "../simd/vfloat4.h"
#include "packet.h"

namespace tandem {
TANDEM_ISA_BEGIN

struct PacketTriangleHit {
    vfloat4 t, u, v;
};

// Returns the lanes of `active` that hit the triangle with tmin <= t <= tmax.
inline vbool4 intersect_triangle_packet(const RayPacket4& p, const LeafTriangle& tri, vbool4 active, vfloat4 tmax,
                                        PacketTriangleHit& out) {
    vfloat4 a[3], b[3], c[3];
    for (int k = 0; k < 3; ++k) {
        a[k] = vfloat4(tri.p0[k]) - p.org[k];
        b[k] = vfloat4(tri.p1[k]) - p.org[k];
        c[k] = vfloat4(tri.p2[k]) - p.org[k];
    }
    vfloat4 akx, aky, akz, bkx, bky, bkz, ckx, cky, ckz;
    if (p.uniform_shear) {
        const int first = active.any() ? first_lane(active.bits()) : 0;
        const int kx = p.kx[first], ky = p.ky[first], kz = p.kz[first];
        akx = a[kx]; aky = a[ky]; akz = a[kz];
        bkx = b[kx]; bky = b[ky]; bkz = b[kz];
        ckx = c[kx]; cky = c[ky]; ckz = c[kz];
    } else {
        akx = RayPacket4::pick(p.kx_is, a); aky = RayPacket4::pick(p.ky_is, a); akz = RayPacket4::pick(p.kz_is, a);
        bkx = RayPacket4::pick(p.kx_is, b); bky = RayPacket4::pick(p.ky_is, b); bkz = RayPacket4::pick(p.kz_is, b);
        ckx = RayPacket4::pick(p.kx_is, c); cky = RayPacket4::pick(p.ky_is, c); ckz = RayPacket4::pick(p.kz_is, c);
    }
    const vfloat4 ax = akx - p.sx * akz;
    const vfloat4 ay = aky - p.sy * akz;
    const vfloat4 bx = bkx - p.sx * bkz;
    const vfloat4 by = bky - p.sy * bkz;
    const vfloat4 cx = ckx - p.sx * ckz;
    const vfloat4 cy = cky - p.sy * ckz;

    vfloat4 eu = cx * by - cy * bx;
    vfloat4 ev = ax * cy - ay * cx;
    vfloat4 ew = bx * ay - by * ax;

    const vfloat4 zero(0.0f);
    const vbool4 on_edge = active & ((eu == zero) | (ev == zero) | (ew == zero));
    if (on_edge.any()) {
        // Same double-precision re-evaluation as the scalar test, lane by lane.
        float u4[4], v4[4], w4[4];
        eu.store(u4);
        ev.store(v4);
        ew.store(w4);
        for (int i = 0; i < 4; ++i) {
            if (!on_edge[i]) continue;
            const double dax = ax[i], day = ay[i], dbx = bx[i], dby = by[i], dcx = cx[i], dcy = cy[i];
            u4[i] = static_cast<float>(dcx * dby - dcy * dbx);
            v4[i] = static_cast<float>(dax * dcy - day * dcx);
            w4[i] = static_cast<float>(dbx * day - dby * dax);
        }
        eu = vfloat4::load(u4);
        ev = vfloat4::load(v4);
        ew = vfloat4::load(w4);
    }

    const vbool4 any_negative = (eu < zero) | (ev < zero) | (ew < zero);
    const vbool4 any_positive = (eu > zero) | (ev > zero) | (ew > zero);
    vbool4 hit = andnot(active, any_negative & any_positive);
    const vfloat4 det = eu + ev + ew;
    hit = andnot(hit, det == zero);
    if (hit.none()) return hit;

    const vfloat4 az = p.sz * akz;
    const vfloat4 bz = p.sz * bkz;
    const vfloat4 cz = p.sz * ckz;
    const vfloat4 scaled_t = eu * az + ev * bz + ew * cz;
    const vfloat4 inv_det = vfloat4(1.0f) / det;
    const vfloat4 t = scaled_t * inv_det;
    hit = hit & (t >= p.tmin) & (t <= tmax);  // ordered compares: NaN lanes drop out
    const vbool4 check_front = hit & (p.tmin >= zero);
    if (check_front.any()) {
        // Same error bound as the scalar test (core/triangle.h), lane by lane.
        const auto max3 = [](vfloat4 x, vfloat4 y, vfloat4 z) { return vmax(vmax(vabs(x), vabs(y)), vabs(z)); };
        const vfloat4 error = triangle_t_error(max3(ax, bx, cx), max3(ay, by, cy), max3(az, bz, cz),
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
