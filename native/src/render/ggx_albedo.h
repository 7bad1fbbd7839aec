// What single-scatter GGX loses, and Cycles' "Multiscatter GGX" gives back (kernel/closure/
// bsdf_microfacet.h, microfacet_ggx_preserve_energy, after Kulla & Conty 2017, "Revisiting
// Physically Based Shading at Imageworks"). A GGX reflector with Fresnel 1 returns the
// fraction E(roughness, mu) of the light from a direction at cosine mu to its normal after
// one scattering between microfacets; the rest, 1 - E, bounces again. Multiscatter GGX
// scales the single-scatter lobe by
//     1 + F_ms (1 - E) / E,   F_ms = F_avg E_avg / (1 - F_avg (1 - E_avg)),
// where E_avg is E averaged over the hemisphere (cosine-weighted) and F_avg the lobe's
// Fresnel averaged likewise: with F = 1 the lobe then returns all of the light, and
// coloured metal keeps the saturation of light that bounced several times.
//
// E and E_avg come from a quadrature of the same GGX model the renderer samples
// (microfacet.h), on the grid Cycles' tables use (32 roughnesses by 32 cosines, each
// i / 31, clamped to at least 1e-4), computed once per process, on first use.
#pragma once

#include "../core/vec.h"

namespace tandem {

class GgxAlbedoTable {
public:
    static constexpr int kSize = 32;

    // E at (roughness, mu), bilinear between grid points, both clamped to [0, 1].
    float directional(float roughness, float mu) const;
    // E_avg at `roughness`, linear between grid points.
    float average(float roughness) const;

    // The table, computed by the first call (which takes a few tens of milliseconds; every
    // later call returns it at once, from any thread).
    static const GgxAlbedoTable& get();

private:
    GgxAlbedoTable();

    float directional_[kSize][kSize];  // [mu index][roughness index]
    float average_[kSize];
};

// Schlick's Fresnel from F0 averaged over the hemisphere, cosine-weighted:
// 2 * integral of F(mu) mu dmu = F0 + (1 - F0) / 21 (Cycles' F82-tint F_ss with a white tint).
inline Vec3f schlick_fresnel_average(const Vec3f& f0) { return f0 + (Vec3f(1.0f) - f0) * (1.0f / 21.0f); }

// The multiscatter factor on a single-scatter GGX lobe of the given roughness, seen from
// a direction at cosine `mu` to its normal, whose Fresnel averages `f_avg` per channel.
Vec3f ggx_multiscatter_scale(float roughness, float mu, const Vec3f& f_avg);

}  // namespace tandem
