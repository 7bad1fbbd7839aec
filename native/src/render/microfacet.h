// The GGX microfacet model as Cycles' Principled BSDF uses it (kernel/closure/
// bsdf_microfacet.h): the GGX distribution of normals with alpha = roughness^2 (Walter et
// al. 2007, "Microfacet Models for Refraction through Rough Surfaces"), Smith's
// height-correlated masking-shadowing G2 = 1 / (1 + Lambda(wi) + Lambda(wo)) (Heitz 2014,
// "Understanding the Masking-Shadowing Function"), and normals drawn from the distribution
// of normals visible from wi (Heitz 2018, "Sampling the GGX Distribution of Visible
// Normals"), so a direction sampled about such a normal has the weight F * G2 / G1(wi).
//
// Single scattering: light that bounces between microfacets is lost, as with Cycles' "GGX"
// distribution; for metal with its default "Multiscatter GGX", ggx_albedo.h adds that
// energy back.
//
// All directions are unit vectors pointing away from the surface point; `n` is the
// (shading) normal on the side of wi.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>

#include "../core/vec.h"
#include "scatter.h"

namespace tandem {

// Below this alpha_x * alpha_y a lobe is a delta: sampled as the ideal mirror and glass
// and never evaluated for a light direction. Cycles' BSDF_ROUGHNESS_SQ_THRESH: roughness
// below (2e-10)^(1/4) ~ 0.0038 is smooth there too, and GGX's D overflows float not far
// below it.
constexpr float kSingularGgxAlpha2 = 2e-10f;

// Relative IORs this close to 1 refract straight on: the refraction half vector
// -(eta wo + wi) vanishes, so the lobe is a delta (Cycles' |eta - 1| < 1e-4 test).
constexpr float kStraightRefractionEta = 1e-4f;

// GGX alpha of a Principled roughness, and its square.
constexpr float ggx_alpha(float roughness) { return roughness * roughness; }
constexpr float ggx_alpha2(float roughness) { return ggx_alpha(roughness) * ggx_alpha(roughness); }

// Smith's Lambda of GGX for a direction at cosine `cos_n` (> 0) to the normal (Heitz 2014,
// eq. 72). (In double too, for the albedo tables' quadratures.)
template <class Real>
inline Real ggx_lambda(Real alpha2, Real cos_n) {
    const Real cos2 = cos_n * cos_n;
    const Real tan2 = std::max(Real(0), Real(1) - cos2) / cos2;
    return Real(0.5) * (std::sqrt(Real(1) + alpha2 * tan2) - Real(1));
}

// The GGX distribution of normals at cosine `cos_nh` between the normal and the microfacet normal.
inline float ggx_distribution(float alpha2, float cos_nh) {
    const float cos2 = std::min(cos_nh * cos_nh, 1.0f);
    const float denominator = (1.0f - cos2) + alpha2 * cos2;
    return alpha2 / (std::numbers::pi_v<float> * denominator * denominator);
}

// A microfacet normal from GGX's distribution of normals visible from wi (above n), from
// (u1, u2) in [0, 1)^2 (Heitz 2018, sections 3-4: wi stretched to the unit-roughness
// configuration, a point on the projected hemisphere, stretched back).
inline Vec3f sample_ggx_visible_normal(const Vec3f& n, const Vec3f& wi, float alpha, float u1, float u2) {
    Vec3f t, b;
    orthonormal_basis(n, t, b);
    const Vec3f stretched = normalize(Vec3f(alpha * dot(wi, t), alpha * dot(wi, b), dot(wi, n)));
    // A basis around the stretched direction; at normal incidence any basis does.
    const float len2 = stretched.x * stretched.x + stretched.y * stretched.y;
    const Vec3f t1 = len2 > 0.0f ? Vec3f(-stretched.y, stretched.x, 0.0f) / std::sqrt(len2) : Vec3f(1.0f, 0.0f, 0.0f);
    const Vec3f t2 = cross(stretched, t1);
    float p1, p2;
    concentric_disk(u1, u2, p1, p2);
    // Warp the disk so its lower half shrinks to the part of the hemisphere wi sees.
    const float s = 0.5f * (1.0f + stretched.z);
    p2 = (1.0f - s) * std::sqrt(std::max(0.0f, 1.0f - p1 * p1)) + s * p2;
    const Vec3f h = t1 * p1 + t2 * p2 + stretched * std::sqrt(std::max(0.0f, 1.0f - p1 * p1 - p2 * p2));
    const Vec3f local = normalize(Vec3f(alpha * h.x, alpha * h.y, std::max(0.0f, h.z)));
    return t * local.x + b * local.y + n * local.z;
}

// G2 / G1(wi) of a direction wo at cosine `cos_o` (> 0 on either side) to the normal:
// the weight, before Fresnel, of wo sampled about a visible normal.
inline float ggx_sampled_weight(float alpha2, float cos_i, float cos_o) {
    const float lambda_i = ggx_lambda(alpha2, cos_i);
    return (1.0f + lambda_i) / (1.0f + lambda_i + ggx_lambda(alpha2, cos_o));
}

// Schlick's Fresnel reflectance from F0 at cosine `cos` (Cycles' F82-tint model with a
// white tint, the Principled default, is exactly this).
inline Vec3f schlick_fresnel(const Vec3f& f0, float cos) {
    const float m = std::clamp(1.0f - cos, 0.0f, 1.0f);
    const float m5 = (m * m) * (m * m) * m;
    return f0 + (Vec3f(1.0f) - f0) * m5;
}

// GGX reflection, without Fresnel and cosine: D G2 / (4 cos_i cos_o) for wo above n, else
// 0; `cos_hi` receives the cosine of wi to the half vector (for the Fresnel factor).
inline float ggx_reflection(float alpha2, const Vec3f& n, const Vec3f& wi, const Vec3f& wo, float& cos_hi) {
    const float cos_i = dot(n, wi), cos_o = dot(n, wo);
    if (!(cos_i > 0.0f) || !(cos_o > 0.0f)) return 0.0f;
    const Vec3f h = normalize(wi + wo);
    cos_hi = dot(h, wi);
    const float g2 = 1.0f / (1.0f + ggx_lambda(alpha2, cos_i) + ggx_lambda(alpha2, cos_o));
    return ggx_distribution(alpha2, dot(n, h)) * g2 / (4.0f * cos_i * cos_o);
}

// GGX refraction, without Fresnel and cosine, for wo below n through a boundary of
// relative IOR eta_t = n_far / n_near (Walter et al. 2007, eq. 21, with radiance not
// scaled by eta^2, as Cycles and Tandem's ideal glass have it):
//   D G2 eta_t^2 |wi.h| |wo.h| / (cos_i |cos_o| |wi + eta_t wo|^2),  h = +-(wi + eta_t wo) / |...|
// with h turned to n's side (-(wi + eta_t wo) faces away from it where eta_t < 1, leaving
// a denser medium), or 0 where wo is not below n or no microfacet refracts wi into wo.
inline float ggx_refraction(float alpha2, const Vec3f& n, const Vec3f& wi, const Vec3f& wo, float eta_t,
                            float& cos_hi) {
    const float cos_i = dot(n, wi), cos_o = dot(n, wo);
    if (!(cos_i > 0.0f) || !(cos_o < 0.0f) || std::fabs(eta_t - 1.0f) < kStraightRefractionEta) return 0.0f;
    const Vec3f half = -(wi + wo * eta_t);
    const float len2 = dot(half, half);
    if (!(len2 > 0.0f)) return 0.0f;
    Vec3f h = half / std::sqrt(len2);
    if (dot(h, n) < 0.0f) h = -h;
    cos_hi = dot(h, wi);
    const float cos_ho = dot(h, wo);
    // The microfacet must face wi and n, with wo behind it.
    if (!(dot(h, n) > 0.0f) || !(cos_hi > 0.0f) || !(cos_ho < 0.0f)) return 0.0f;
    const float g2 = 1.0f / (1.0f + ggx_lambda(alpha2, cos_i) + ggx_lambda(alpha2, -cos_o));
    return ggx_distribution(alpha2, dot(n, h)) * g2 * eta_t * eta_t * cos_hi * -cos_ho / (cos_i * -cos_o * len2);
}

}  // namespace tandem
