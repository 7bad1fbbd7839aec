// Directions a surface scatters into: cosine-weighted hemisphere rays (AO, diffuse GI)
// and the ideal mirror and refraction directions with the dielectric Fresnel factor; and
// the disk map that lights and microfacet normals sample from.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>

#include "../core/vec.h"

namespace tandem {

// Uniform point on the unit disk from [0, 1)^2 (Shirley and Chiu's concentric map, so
// stratified samples stay stratified).
inline void concentric_disk(float u1, float u2, float& x, float& y) {
    const float a = 2.0f * u1 - 1.0f, b = 2.0f * u2 - 1.0f;
    if (a == 0.0f && b == 0.0f) {
        x = y = 0.0f;
        return;
    }
    constexpr float kQuarterPi = 0.25f * std::numbers::pi_v<float>;
    float r, phi;
    if (std::fabs(a) > std::fabs(b)) {
        r = a;
        phi = kQuarterPi * (b / a);
    } else {
        r = b;
        phi = 2.0f * kQuarterPi - kQuarterPi * (a / b);
    }
    x = r * std::cos(phi);
    y = r * std::sin(phi);
}

// sin and cos of the angle 2 pi u, for u in [0, 1] (a fraction of a turn, as samplers draw
// azimuths). The turn is split into quarters exactly (4u and its distance to the nearest
// whole quarter are exact in float), and the remaining angle, within +-pi/4, goes through
// Taylor polynomials of degrees 9 and 8, whose truncation errors (1.7e-9 and 2.4e-8) lie
// below float rounding. Checked over every u = k / 2^24: within 9.3e-8 of sin and cos of
// 2 pi u, where libm's sinf and cosf of the float angle 2 pi u are 4.1e-7 off (that angle's
// own rounding), and 2.4 against 10.2 ns a call on random azimuths: it sits on every AO
// and diffuse ray's path.
inline void sincos_turn(float u, float& sin_out, float& cos_out) {
    const float quarters = 4.0f * u;
    // The nearest whole quarter (u >= 0, so truncation rounds down; a tie either way leaves
    // |x| at pi/4, where both polynomials hold). By conversion, not nearbyint, which the
    // compiler would not vectorize.
    const int quarter_index = static_cast<int>(quarters + 0.5f);
    const float whole = static_cast<float>(quarter_index);
    const float x = (quarters - whole) * (0.5f * std::numbers::pi_v<float>);
    const float x2 = x * x;
    const float sin_x = x * (1.0f + x2 * (-1.0f / 6.0f + x2 * (1.0f / 120.0f + x2 * (-1.0f / 5040.0f + x2 * (1.0f / 362880.0f)))));
    const float cos_x = 1.0f + x2 * (-0.5f + x2 * (1.0f / 24.0f + x2 * (-1.0f / 720.0f + x2 * (1.0f / 40320.0f))));
    // The angle is whole quarter turns plus x: rotate (cos x, sin x) by them, without a
    // branch (the quarter of a random azimuth is not predictable): odd quarters swap sin
    // and cos, and the signs follow the quarter's bits.
    const int quarter = quarter_index & 3;
    const bool swap = (quarter & 1) != 0;
    const float s = swap ? cos_x : sin_x;
    const float c = swap ? sin_x : cos_x;
    sin_out = (quarter & 2) != 0 ? -s : s;
    cos_out = ((quarter + 1) & 2) != 0 ? -c : c;
}

// Cosine-weighted directions around the unit normal `n` from (u1, u2) in [0, 1)^2
// (Malley's method: uniform on the disk, projected up), density cos / pi (cosine_about_pdf).
// The frame about `n` is made once for all of a point's rays (AO takes several).
// Where `n` is a bent shading normal the direction may lie below the geometric surface: a
// diffuse bounce ends there, as in Cycles.
struct CosineFrame {
    Vec3f t, b, n;

    explicit CosineFrame(const Vec3f& normal) : n(normal) { orthonormal_basis(n, t, b); }

    Vec3f direction(float u1, float u2) const { return in_frame(t, b, n, u1, u2); }

    // A direction about the frame (t, b, n), as direction() gives it, but one that the
    // shading normal n puts below the geometric surface (normal `ng`, same side as n)
    // mirrored back above it, so that AO rays, which stand for the sky above the surface,
    // never start into the surface they leave. Branch-free and always inlined: a loop of
    // a point's AO rays vectorizes (AoRayMaker, ao_rays.h).
    [[gnu::always_inline]] static Vec3f direction_above(const Vec3f& t, const Vec3f& b, const Vec3f& n,
                                                        const Vec3f& ng, float u1, float u2) {
        const Vec3f d = in_frame(t, b, n, u1, u2);
        const float below = dot(d, ng);
        // 2 below where below <= 0, else 0, exactly, and without a comparison (which the
        // compiler does not vectorize under strict floating-point exception semantics).
        const float lift = below - std::fabs(below);
        return d - ng * lift;
    }

private:
    [[gnu::always_inline]] static Vec3f in_frame(const Vec3f& ft, const Vec3f& fb, const Vec3f& fn, float u1,
                                                 float u2) {
        const float r = std::sqrt(u1);
        const float up = std::sqrt(std::max(0.0f, 1.0f - u1));
        float sin_phi, cos_phi;
        sincos_turn(u2, sin_phi, cos_phi);
        return ft * (r * cos_phi) + fb * (r * sin_phi) + fn * up;
    }
};

inline Vec3f cosine_about(float u1, float u2, const Vec3f& n) { return CosineFrame(n).direction(u1, u2); }

inline float cosine_about_pdf(const Vec3f& n, const Vec3f& d) {
    return std::max(0.0f, dot(n, d)) * std::numbers::inv_pi_v<float>;
}

// Mirror direction of `d` about the unit normal `n`.
inline Vec3f reflect(const Vec3f& d, const Vec3f& n) { return d - n * (2.0f * dot(d, n)); }

// The normal the specular lobes take at a shading normal `n` (unit; bent by interpolation
// or a map) where the mirror image of the view direction `wi` (unit, above the geometric
// normal `ng`) would leave the surface too low: `n` turned toward `ng`, in their common
// plane, just far enough that the mirror image of wi makes a cosine of
// t = min(0.9 wi.ng, 0.01) with ng, as Cycles does (its Bump Map Correction, on by
// default: ensure_valid_specular_reflection). Unchanged where the mirror image already
// clears t. In the frame z = ng, x = n's part across ng, the turned normal (x, z) with
// x^2 + z^2 = 1 must satisfy 2 (wi.n') z - wi_z = t; squaring gives a quadratic in z^2,
// 4 a z^4 - 2 b z^2 + c = 0 with a = wi_x^2 + wi_z^2, b = 2 (a + wi_z t), c = (t + wi_z)^2,
// of whose two roots the sign of wi_x picks the one that solves the unsquared equation.
inline Vec3f valid_specular_normal(const Vec3f& ng, const Vec3f& wi, const Vec3f& n) {
    const float wi_z = dot(wi, ng);
    // Reflections may always leave at least as low as the view arrives (Cycles' threshold).
    const float threshold = std::min(0.9f * wi_z, 0.01f);
    const Vec3f mirrored = n * (2.0f * dot(n, wi)) - wi;
    if (dot(mirrored, ng) >= threshold) return n;
    const Vec3f across = n - ng * dot(n, ng);
    const float across_length = std::sqrt(dot(across, across));
    const Vec3f x = across_length > 0.0f ? across / across_length : n;
    const float wi_x = dot(wi, x);
    const float a = wi_x * wi_x + wi_z * wi_z;
    if (!(a > 0.0f)) return n;  // wi along ng's plane and across n's turn: nothing to solve
    const float b = 2.0f * (a + wi_z * threshold);
    const float c = (threshold + wi_z) * (threshold + wi_z);
    const float root = std::sqrt(std::max(0.0f, b * b - 4.0f * a * c));
    const float z2 = 0.25f * (wi_x < 0.0f ? b + root : b - root) / a;
    return x * std::sqrt(std::max(0.0f, 1.0f - z2)) + ng * std::sqrt(std::max(0.0f, z2));
}

// Unpolarised Fresnel reflectance of a smooth dielectric boundary, for the cosine of the
// incident angle (> 0) and eta = n_incident / n_transmitted; 1 under total internal reflection.
// (In double too, for the albedo tables' quadratures.)
template <class Real>
inline Real fresnel_dielectric(Real cos_i, Real eta) {
    const Real sin2_t = eta * eta * std::max(Real(0), Real(1) - cos_i * cos_i);
    if (sin2_t >= Real(1)) return Real(1);
    const Real cos_t = std::sqrt(Real(1) - sin2_t);
    const Real rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    const Real rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return Real(0.5) * (rs * rs + rp * rp);
}

// Refraction of the unit direction `d` through the unit normal `n` that faces it
// (dot(d, n) < 0), with eta as above. Returns false under total internal reflection.
inline bool refract(const Vec3f& d, const Vec3f& n, float eta, Vec3f& out) {
    const float cos_i = -dot(d, n);
    const float sin2_t = eta * eta * std::max(0.0f, 1.0f - cos_i * cos_i);
    if (sin2_t >= 1.0f) return false;
    const float cos_t = std::sqrt(1.0f - sin2_t);
    out = d * eta + n * (eta * cos_i - cos_t);
    return true;
}

}  // namespace tandem
