// A 2x2 ray packet in structure-of-arrays form, plus the per-lane constants the box and
// triangle tests need. Lanes whose ray is invalid (see ray_is_valid) start inactive.
#pragma once

#include "../simd/isa.h"

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "../core/ray.h"
#include "../core/triangle.h"
#include "../simd/vfloat4.h"

namespace tandem {
TANDEM_ISA_BEGIN

// What an unused lane holds: finite, non-zero, and an empty interval.
inline constexpr Ray kInactiveRay{{0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 1.0f}, 0.0f, -1.0f};

struct RayPacket4 {
    vfloat4 org[3];
    vfloat4 dir[3];
    vfloat4 inv_dir[3];
    vbool4 negative[3];  // sign of inv_dir: which box side each lane enters first
    vfloat4 tmin;
    vfloat4 tmax;     // the rays' own tmax; the kernels shrink a copy of it as they find hits
    vbool4 valid;     // lanes holding a valid ray
    vfloat4 reach;    // |origin|_inf / |dir|_inf, scales the tie slack (see query.h)
    // Shear of the watertight triangle test, per lane (same values as RayShear for that ray).
    int kx[4], ky[4], kz[4];
    vfloat4 sx, sy, sz;
    bool uniform_shear;  // all valid lanes share (kx, ky, kz): components need no per-lane select
    vbool4 kx_is[3], ky_is[3], kz_is[3];

    RayPacket4() = default;  // uninitialised; load() fills it
    RayPacket4(const Ray* rays, int count) { load(rays, count); }

    // Fills the packet from `count` (1..4) rays; missing lanes are inactive. The shear
    // constants are computed with the same operations as RayShear, lane by lane. The rays
    // are read as two 4x4 blocks and transposed (gathering them lane by lane through
    // memory stalled on store forwarding, a sixth of a bundle's time), and checked with
    // ray_is_valid's tests, lane-wise.
    void load(const Ray* rays, int count) {
        static_assert(sizeof(Ray) == 8 * sizeof(float) && offsetof(Ray, dir) == 3 * sizeof(float) &&
                          offsetof(Ray, tmin) == 6 * sizeof(float) && offsetof(Ray, tmax) == 7 * sizeof(float),
                      "a Ray is read as 8 floats: origin, dir, tmin, tmax");
        Ray padded[4];
        if (count < 4) {
            for (int i = 0; i < 4; ++i) padded[i] = i < count ? rays[i] : kInactiveRay;
            rays = padded;
        }
        // Ray i's first half (origin, dir.x) and second half (dir.y, dir.z, tmin, tmax) as
        // rows; transposed, each register holds one component of the 4 rays.
        const float* f = &rays[0].origin.x;
        vfloat4 ox = vfloat4::load(f), oy = vfloat4::load(f + 8), oz = vfloat4::load(f + 16);
        vfloat4 dx = vfloat4::load(f + 24), dy = vfloat4::load(f + 4), dz = vfloat4::load(f + 12);
        vfloat4 t0 = vfloat4::load(f + 20), t1 = vfloat4::load(f + 28);
        transpose(ox, oy, oz, dx);
        transpose(dy, dz, t0, t1);
        const vfloat4 inf(kInfinity), zero(0.0f);
        const auto finite = [&](vfloat4 x) { return vabs(x) < inf; };  // false for NaN
        const vbool4 zero_dir = (dx == zero) & (dy == zero) & (dz == zero);
        const vbool4 ok = andnot(finite(ox) & finite(oy) & finite(oz) & finite(dx) & finite(dy) & finite(dz), zero_dir) &
                          (t0 <= t1);
        // Invalid lanes get a harmless ray so no NaN enters the arithmetic.
        const Ray& none = kInactiveRay;
        org[0] = select(ok, ox, vfloat4(none.origin.x));
        org[1] = select(ok, oy, vfloat4(none.origin.y));
        org[2] = select(ok, oz, vfloat4(none.origin.z));
        dir[0] = select(ok, dx, vfloat4(none.dir.x));
        dir[1] = select(ok, dy, vfloat4(none.dir.y));
        dir[2] = select(ok, dz, vfloat4(none.dir.z));
        for (int a = 0; a < 3; ++a) {
            inv_dir[a] = vfloat4(1.0f) / dir[a];
            negative[a] = signbit(inv_dir[a]);
        }
        tmin = select(ok, t0, vfloat4(none.tmin));
        tmax = select(ok, t1, vfloat4(none.tmax));
        valid = ok;
        choose_shear_axes();
        const vfloat4 dir_kz = pick(kz_is, dir);
        sx = pick(kx_is, dir) / dir_kz;
        sy = pick(ky_is, dir) / dir_kz;
        sz = vfloat4(1.0f) / dir_kz;
        const vfloat4 abs_o = vmax(vmax(vabs(org[0]), vabs(org[1])), vabs(org[2]));
        const vfloat4 abs_d = vmax(vmax(vabs(dir[0]), vabs(dir[1])), vabs(dir[2]));
        reach = abs_o / abs_d;
    }

    // RayShear's axis choice, lane-wise: kz = the largest |dir| component (x before y
    // before z on ties, as max_axis), kx and ky the next two, swapped where dir[kz] < 0.
    void choose_shear_axes() {
        const vfloat4 ax = vabs(dir[0]), ay = vabs(dir[1]), az = vabs(dir[2]);
        kz_is[0] = (ax >= ay) & (ax >= az);
        kz_is[1] = andnot(ay >= az, kz_is[0]);
        kz_is[2] = andnot(andnot(vbool4(true), kz_is[0]), kz_is[1]);
        const vbool4 swap = pick(kz_is, dir) < vfloat4(0.0f);
        for (int a = 0; a < 3; ++a) {
            const vbool4 next = kz_is[(a + 2) % 3];   // kx = kz + 1
            const vbool4 after = kz_is[(a + 1) % 3];  // ky = kz + 2
            kx_is[a] = select(swap, after, next);
            ky_is[a] = select(swap, next, after);
        }
        // Per-lane indices (the uniform path of the triangle test reads one lane's).
        for (int i = 0; i < 4; ++i) {
            kz[i] = kz_is[0][i] ? 0 : (kz_is[1][i] ? 1 : 2);
            kx[i] = kx_is[0][i] ? 0 : (kx_is[1][i] ? 1 : 2);
            ky[i] = ky_is[0][i] ? 0 : (ky_is[1][i] ? 1 : 2);
        }
        uniform_shear = true;
        for (int a = 0; a < 3; ++a) {
            const int on = (valid & kz_is[a]).bits();
            const int on_x = (valid & kx_is[a]).bits();
            if ((on != 0 && on != valid.bits()) || (on_x != 0 && on_x != valid.bits())) uniform_shear = false;
        }
    }

    // Component k (per lane) of a vector given as its three components.
    static vfloat4 pick(const vbool4 is[3], const vfloat4 c[3]) {
        return select(is[0], c[0], select(is[1], c[1], c[2]));
    }

};

// Closest-hit results of one packet, and the distance each lane still searches to.
struct PacketHits {
    // User-provided, not implicit: GCC compiles implicit members without the kernels'
    // target pragma (trace_kernels.cpp), so their vfloat4 broadcasts could not inline.
    PacketHits() {}  // NOLINT(modernize-use-equals-default)
    vfloat4 cull{kInfinity};  // the ray's tmax, then just beyond its best hit (query.h)
    vfloat4 t{kInfinity};
    vfloat4 u{0.0f};
    vfloat4 v{0.0f};
    std::int32_t prim[4] = {kNoHit, kNoHit, kNoHit, kNoHit};
};

TANDEM_ISA_END
}  // namespace tandem
