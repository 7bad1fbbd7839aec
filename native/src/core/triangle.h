// Watertight ray/triangle intersection (Woop, Benthin, Wald 2013, "Watertight Ray/Triangle
// Intersection"). The ray is sheared so that it points along +z; the three edge functions
// are then evaluated in 2D. Edges shared by two triangles produce exactly negated edge
// values, so a ray can never slip through a shared edge or vertex.
#pragma once

#include "../simd/isa.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "float_bounds.h"
#include "ray.h"
#include "vec.h"

namespace tandem {
TANDEM_ISA_BEGIN

// Per-ray constants of the shear transform, computed once per ray.
struct RayShear {
    int kx = 0, ky = 1, kz = 2;
    float sx = 0.0f, sy = 0.0f, sz = 1.0f;

    explicit RayShear(const Vec3f& dir) {
        kz = max_axis(vabs(dir));
        kx = (kz + 1) % 3;
        ky = (kx + 1) % 3;
        // Swapping keeps the winding, so a front face stays a front face after the shear.
        if (dir[kz] < 0.0f) std::swap(kx, ky);
        sx = dir[kx] / dir[kz];
        sy = dir[ky] / dir[kz];
        sz = 1.0f / dir[kz];
    }
};

struct TriangleHit {
    float t, u, v;
};

// Rounding-error bound of the test's t (pbrt-v4, Triangle::Intersect, after Woop et al.):
// a hit whose computed t is not above it may in truth lie behind the origin. From the
// largest magnitudes of the sheared vertex coordinates (x, y), their scaled depths (z),
// the edge values, and |1/det|. Written once for float and for vfloat4 lanes.
template <class F>
F triangle_t_error(F max_x, F max_y, F max_z, F max_e, F abs_inv_det) {
    const F delta_z = F(gamma_bound(3)) * max_z;
    const F delta_x = F(gamma_bound(5)) * (max_x + max_z);
    const F delta_y = F(gamma_bound(5)) * (max_y + max_z);
    const F delta_e = F(2.0f) * (F(gamma_bound(2)) * max_x * max_y + delta_y * max_x + delta_x * max_y);
    return F(3.0f) * (F(gamma_bound(3)) * max_e * max_z + delta_e * max_z + delta_z * max_e) * abs_inv_det;
}

// Returns true and fills `out` when the ray hits the triangle with tmin <= t <= tmax.
// Degenerate triangles (zero area) never hit: their determinant is exactly zero. When
// tmin >= 0, a hit must also lie conservatively in front of the origin (t above its error
// bound), so a ray leaving a surface never re-hits it at a rounded t of about zero.
inline bool intersect_triangle(const Vec3f& origin, const RayShear& sh, const Vec3f& p0, const Vec3f& p1,
                               const Vec3f& p2, float tmin, float tmax, TriangleHit& out) {
    // The vertices relative to the origin in arrays: Vec3f's operator[] is a chain of
    // comparisons, an array is one indexed load per component.
    const float a[3] = {p0.x - origin.x, p0.y - origin.y, p0.z - origin.z};
    const float b[3] = {p1.x - origin.x, p1.y - origin.y, p1.z - origin.z};
    const float c[3] = {p2.x - origin.x, p2.y - origin.y, p2.z - origin.z};

    const float ax = a[sh.kx] - sh.sx * a[sh.kz];
    const float ay = a[sh.ky] - sh.sy * a[sh.kz];
    const float bx = b[sh.kx] - sh.sx * b[sh.kz];
    const float by = b[sh.ky] - sh.sy * b[sh.kz];
    const float cx = c[sh.kx] - sh.sx * c[sh.kz];
    const float cy = c[sh.ky] - sh.sy * c[sh.kz];

    float eu = cx * by - cy * bx;
    float ev = ax * cy - ay * cx;
    float ew = bx * ay - by * ax;

    // An edge value of exactly zero may be a rounding artefact; re-evaluate all three in
    // double precision, where the products of floats are exact. (| rather than ||: one
    // branch for the three comparisons, which are rarely true.)
    if ((eu == 0.0f) | (ev == 0.0f) | (ew == 0.0f)) {
        eu = static_cast<float>(static_cast<double>(cx) * by - static_cast<double>(cy) * bx);
        ev = static_cast<float>(static_cast<double>(ax) * cy - static_cast<double>(ay) * cx);
        ew = static_cast<float>(static_cast<double>(bx) * ay - static_cast<double>(by) * ax);
    }

    if ((eu < 0.0f || ev < 0.0f || ew < 0.0f) && (eu > 0.0f || ev > 0.0f || ew > 0.0f)) return false;
    const float det = eu + ev + ew;
    if (det == 0.0f) return false;

    const float az = sh.sz * a[sh.kz];
    const float bz = sh.sz * b[sh.kz];
    const float cz = sh.sz * c[sh.kz];
    const float scaled_t = eu * az + ev * bz + ew * cz;

    const float inv_det = 1.0f / det;
    const float t = scaled_t * inv_det;
    if (!(t >= tmin && t <= tmax)) return false;  // also rejects NaN
    if (tmin >= 0.0f) {
        const auto max3 = [](float x, float y, float z) { return std::max(std::max(std::fabs(x), std::fabs(y)), std::fabs(z)); };
        const float error = triangle_t_error(max3(ax, bx, cx), max3(ay, by, cy), max3(az, bz, cz), max3(eu, ev, ew),
                                             std::fabs(inv_det));
        if (!(t > error)) return false;
    }
    out.t = t;
    out.u = ev * inv_det;
    out.v = ew * inv_det;
    return true;
}

TANDEM_ISA_END
}  // namespace tandem
