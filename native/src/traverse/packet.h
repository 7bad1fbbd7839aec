// A ray packet in structure-of-arrays form, plus the per-lane constants the box and
// triangle tests need: RayPacket4 (2x2 rays, vfloat4) and the wide packets of the ISA
// (RayPacket<vfloatw>: 8 rays on AVX2, 16 on AVX-512; simd/vfloat16.h). Lanes whose ray
// is invalid (see ray_is_valid) start inactive.
#pragma once

#include "../simd/isa.h"

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "../core/ray.h"
#include "../core/triangle.h"
#include "../simd/vfloat16.h"
#include "../simd/vfloat4.h"

namespace tandem {
TANDEM_ISA_BEGIN

// What an unused lane holds: finite, non-zero, and an empty interval.
inline constexpr Ray kInactiveRay{{0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 1.0f}, 0.0f, -1.0f};

// Writes the components of `count` (0..4) rays as columns: origin, direction, tmin, tmax,
// with invalid and missing lanes replaced by kInactiveRay, and which lanes are valid. The
// rays are read as two 4x4 blocks and transposed (gathering them lane by lane through
// memory stalled on store forwarding, a sixth of a bundle's time), and checked with
// ray_is_valid's tests, lane-wise. A function writing to its caller's fields rather than
// a struct the caller copies from: GCC copied such a struct's adjacent fields with 32-byte
// loads of 16-byte stores, which stall on store forwarding too.
[[gnu::always_inline]] inline void transpose_rays4(const Ray* rays, int count, vfloat4 (&org)[3], vfloat4 (&dir)[3],
                                                   vfloat4& tmin, vfloat4& tmax, vbool4& valid) {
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
    valid = andnot(finite(ox) & finite(oy) & finite(oz) & finite(dx) & finite(dy) & finite(dz), zero_dir) &
            (t0 <= t1);
    // Invalid lanes get a harmless ray so no NaN enters the arithmetic.
    const Ray& none = kInactiveRay;
    org[0] = select(valid, ox, vfloat4(none.origin.x));
    org[1] = select(valid, oy, vfloat4(none.origin.y));
    org[2] = select(valid, oz, vfloat4(none.origin.z));
    dir[0] = select(valid, dx, vfloat4(none.dir.x));
    dir[1] = select(valid, dy, vfloat4(none.dir.y));
    dir[2] = select(valid, dz, vfloat4(none.dir.z));
    tmin = select(valid, t0, vfloat4(none.tmin));
    tmax = select(valid, t1, vfloat4(none.tmax));
}

template <class VF>
struct RayPacket {
    using VB = typename VF::Mask;
    static constexpr int kWidth = VF::kWidth;

    VF org[3];
    VF dir[3];
    VF inv_dir[3];
    VB negative[3];  // sign of inv_dir: which box side each lane enters first
    VF tmin;
    VF tmax;     // the rays' own tmax; the kernels shrink a copy of it as they find hits
    VB valid;    // lanes holding a valid ray
    VF reach;    // |origin|_inf / |dir|_inf, scales the tie slack (see query.h)
    // Shear of the watertight triangle test, per lane (same values as RayShear for that ray).
    int kx[kWidth], ky[kWidth], kz[kWidth];
    VF sx, sy, sz;
    bool uniform_shear;  // all valid lanes share (kx, ky, kz): components need no per-lane select
    VB kx_is[3], ky_is[3], kz_is[3];
    // All valid lanes' directions have the same signs (the packet heads into one octant),
    // and which: a box test then picks each slab's near and far planes once for the packet.
    bool one_octant;
    bool octant_negative[3];

    RayPacket() = default;  // uninitialised; load() fills it
    RayPacket(const Ray* rays, int count) { load(rays, count); }

    // Fills the packet from `count` (1..kWidth) rays; missing lanes are inactive. The
    // shear constants are computed with the same operations as RayShear, lane by lane.
    void load(const Ray* rays, int count) {
        if constexpr (kWidth == 4) {
            transpose_rays4(rays, count, org, dir, tmin, tmax, valid);
        } else {
            // Groups of 4 rays, transposed 4 at a time and joined in registers.
            constexpr int kGroups = kWidth / 4;
            vfloat4 o[3][kGroups], d[3][kGroups], t0[kGroups], t1[kGroups];
            int valid_bits = 0;
            for (int g = 0; g < kGroups; ++g) {
                const int in_group = count - 4 * g;
                vfloat4 go[3], gd[3];
                vbool4 v;
                transpose_rays4(in_group > 0 ? rays + 4 * g : rays, in_group < 0 ? 0 : in_group, go, gd, t0[g], t1[g], v);
                for (int a = 0; a < 3; ++a) {
                    o[a][g] = go[a];
                    d[a][g] = gd[a];
                }
                valid_bits |= v.bits() << (4 * g);
            }
            for (int a = 0; a < 3; ++a) {
                org[a] = VF::join(o[a]);
                dir[a] = VF::join(d[a]);
            }
            tmin = VF::join(t0);
            tmax = VF::join(t1);
            valid = VB::from_bits(valid_bits);
        }
        one_octant = true;
        for (int a = 0; a < 3; ++a) {
            inv_dir[a] = VF(1.0f) / dir[a];
            negative[a] = signbit(inv_dir[a]);
            const int negative_lanes = (negative[a] & valid).bits();
            octant_negative[a] = negative_lanes != 0;
            one_octant = one_octant && (negative_lanes == 0 || negative_lanes == valid.bits());
        }
        choose_shear_axes();
        const VF dir_kz = pick(kz_is, dir);
        sx = pick(kx_is, dir) / dir_kz;
        sy = pick(ky_is, dir) / dir_kz;
        sz = VF(1.0f) / dir_kz;
        const VF abs_o = vmax(vmax(vabs(org[0]), vabs(org[1])), vabs(org[2]));
        const VF abs_d = vmax(vmax(vabs(dir[0]), vabs(dir[1])), vabs(dir[2]));
        reach = abs_o / abs_d;
    }

    // RayShear's axis choice, lane-wise: kz = the largest |dir| component (x before y
    // before z on ties, as max_axis), kx and ky the next two, swapped where dir[kz] < 0.
    void choose_shear_axes() {
        const VF ax = vabs(dir[0]), ay = vabs(dir[1]), az = vabs(dir[2]);
        kz_is[0] = (ax >= ay) & (ax >= az);
        kz_is[1] = andnot(ay >= az, kz_is[0]);
        kz_is[2] = andnot(andnot(VB(true), kz_is[0]), kz_is[1]);
        const VB swap = pick(kz_is, dir) < VF(0.0f);
        for (int a = 0; a < 3; ++a) {
            const VB next = kz_is[(a + 2) % 3];   // kx = kz + 1
            const VB after = kz_is[(a + 1) % 3];  // ky = kz + 2
            kx_is[a] = select(swap, after, next);
            ky_is[a] = select(swap, next, after);
        }
        // Per-lane indices (the uniform path of the triangle test reads one lane's).
        const int kz0 = kz_is[0].bits(), kz1 = kz_is[1].bits();
        const int kx0 = kx_is[0].bits(), kx1 = kx_is[1].bits();
        const int ky0 = ky_is[0].bits(), ky1 = ky_is[1].bits();
        const auto axis = [](int is0, int is1, int i) { return (is0 >> i) & 1 ? 0 : ((is1 >> i) & 1 ? 1 : 2); };
        for (int i = 0; i < kWidth; ++i) {
            kz[i] = axis(kz0, kz1, i);
            kx[i] = axis(kx0, kx1, i);
            ky[i] = axis(ky0, ky1, i);
        }
        uniform_shear = true;
        for (int a = 0; a < 3; ++a) {
            const int on = (valid & kz_is[a]).bits();
            const int on_x = (valid & kx_is[a]).bits();
            if ((on != 0 && on != valid.bits()) || (on_x != 0 && on_x != valid.bits())) uniform_shear = false;
        }
    }

    // Component k (per lane) of a vector given as its three components.
    static VF pick(const VB is[3], const VF c[3]) { return select(is[0], c[0], select(is[1], c[1], c[2])); }
};

using RayPacket4 = RayPacket<vfloat4>;

// Closest-hit results of one packet, and the distance each lane still searches to.
template <class VF>
struct PacketHitsOf {
    // User-provided, not implicit: GCC compiles implicit members without the kernels'
    // target pragma (trace_kernels.cpp), so their vector broadcasts could not inline.
    PacketHitsOf() {
        for (std::int32_t& p : prim) p = kNoHit;
    }
    VF cull{kInfinity};  // the ray's tmax, then just beyond its best hit (query.h)
    VF t{kInfinity};
    VF u{0.0f};
    VF v{0.0f};
    std::int32_t prim[VF::kWidth];
};

using PacketHits = PacketHitsOf<vfloat4>;

TANDEM_ISA_END
}  // namespace tandem
