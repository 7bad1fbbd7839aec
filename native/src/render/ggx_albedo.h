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
// Rough glass likewise, with E that of the dielectric boundary (reflection weighted by the
// Fresnel factor, refraction by the rest) for the boundary's relative IOR, and with its
// transmission tint in place of F_avg (Cycles: "the transmissive tint makes up most of the
// overall color"); clear glass is scaled by 1 / E.
//
// E and E_avg come from quadratures of the same GGX model the renderer samples
// (microfacet.h), on the grids Cycles' tables use (metal: 32 roughnesses by 32 cosines,
// each i / 31, clamped to at least 1e-4; glass: 16 roughnesses by 16 cosines by 16 IOR
// coordinates z = F0^(1/4) in [1e-4, 0.99], for relative IORs above 1 and, apart, below),
// each computed once per process, on first use.
//
// The Principled specular layer's table (GgxSpecularLayerTable) is not an albedo: it is the
// mean, over the visible normals, of where the layer's Fresnel factor lies between F0 and
// 1, from which Cycles estimates the light the layer reflects (specular_layer.h).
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

// The same for glass: E(roughness, mu, ior) and E_avg(roughness, ior) of a GGX dielectric
// boundary of relative IOR `ior` (n_transmitted / n_incident, either side of 1).
class GgxGlassAlbedoTable {
public:
    static constexpr int kSize = 16;

    float directional(float roughness, float mu, float ior) const;  // trilinear
    float average(float roughness, float ior) const;                // bilinear
    // Computed by the first call, spread over all cores (about 0.5 s of one core: 0.25 s
    // on two).
    static const GgxGlassAlbedoTable& get();

private:
    GgxGlassAlbedoTable();

    // [relative IOR above 1, below 1][IOR coordinate][mu][roughness]
    float directional_[2][kSize][kSize][kSize];
    float average_[2][kSize][kSize];  // [side][IOR coordinate][roughness]
};

// The specular layer's S(roughness, mu, ior): the mean, over GGX(roughness)'s normals
// visible from a direction at cosine mu, of (F(cos_hi) - F0) / (1 - F0) for the dielectric
// Fresnel factor F of relative IOR `ior` (0 where the reflection leaves below the surface):
// Cycles' ggx_gen_schlick_ior_s, on its 16^3 grid (that of the glass tables, IOR above 1).
// A layer whose factor runs from f0 to 1 as F does reflects about f0 + (1 - f0) S.
class GgxSpecularLayerTable {
public:
    static constexpr int kSize = 16;

    float mean_interpolation(float roughness, float mu, float ior) const;  // trilinear
    // Computed by the first call, spread over all cores (0.15 s on one core, 0.10 s on two).
    static const GgxSpecularLayerTable& get();

private:
    GgxSpecularLayerTable();

    float entries_[kSize][kSize][kSize];  // [IOR coordinate][mu][roughness]
};

// Schlick's Fresnel from F0 averaged over the hemisphere, cosine-weighted:
// 2 * integral of F(mu) mu dmu = F0 + (1 - F0) / 21 (Cycles' F82-tint F_ss with a white tint).
inline Vec3f schlick_fresnel_average(const Vec3f& f0) { return f0 + (Vec3f(1.0f) - f0) * (1.0f / 21.0f); }

// The multiscatter factor on a single-scatter GGX lobe of the given roughness, seen from
// a direction at cosine `mu` to its normal, whose Fresnel averages `f_avg` per channel.
Vec3f ggx_multiscatter_scale(float roughness, float mu, const Vec3f& f_avg);

// The factor on a rough glass lobe of relative IOR `ior` (n_transmitted / n_incident)
// seen at cosine `mu`, with transmission tint `tint` per crossing.
Vec3f ggx_glass_multiscatter_scale(float roughness, float mu, float ior, const Vec3f& tint);

}  // namespace tandem
