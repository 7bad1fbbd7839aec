// The Principled BSDF's specular layer, as Cycles has it (kernel/svm/closure.h, "Specular
// component"): a GGX dielectric reflection, of the material's roughness, over the diffuse
// base (the part of weight Alpha * (1 - Metallic) * (1 - Transmission)), whose Fresnel
// factor runs from F0 * Specular Tint at normal incidence to 1 at grazing as the real
// dielectric Fresnel factor of the layer's IOR does. The base below it is darkened by the
// light the layer reflects (Cycles' closure_layering_weight): weighted by 1 minus the
// layer's estimated albedo seen from the view direction, from a table of GGX's mean
// Fresnel interpolation factor (ggx_albedo.h's GgxSpecularLayerTable, Cycles'
// ggx_gen_schlick_ior_s). The layer's IOR is the material's, its F0 scaled by
// 2 * Specular IOR Level (0.5 leaves it as is; 0 removes the layer).
#pragma once

#include <algorithm>
#include <cmath>

#include "../core/vec.h"
#include "ggx_albedo.h"
#include "scatter.h"

namespace tandem {

// F0 of a dielectric of relative IOR `ior` at normal incidence, and back (Cycles' F0_from_ior
// and ior_from_F0, which keeps F0 below 0.99 so the IOR stays finite).
inline float f0_from_ior(float ior) {
    const float r = (ior - 1.0f) / (ior + 1.0f);
    return r * r;
}
constexpr float kLargestLayerF0 = 0.99f;
inline float ior_from_f0(float f0) {
    const float root = std::sqrt(std::clamp(f0, 0.0f, kLargestLayerF0));
    return (1.0f + root) / (1.0f - root);
}

// The layer's F0 before tint, and its IOR, for a material of IOR `ior` and Specular IOR
// Level `level` (Cycles' "IOR adjustment"). An IOR of 1 means no layer.
struct SpecularLayerIor {
    float f0 = 0.0f;
    float eta = 1.0f;

    static SpecularLayerIor of(float ior, float level) {
        SpecularLayerIor out{f0_from_ior(ior), ior};
        if (level != 0.5f) {
            out.f0 *= 2.0f * level;
            out.eta = ior_from_f0(out.f0);
            if (ior < 1.0f) out.eta = 1.0f / out.eta;
        }
        return out;
    }
};

// The layer at one material: its weight and its Fresnel factor.
struct SpecularLayer {
    float weight = 0.0f;     // 0: none
    float eta = 1.0f;        // n_layer / n_outside (the same from either side: the layer is opaque)
    float f0_real = 0.0f;    // the dielectric Fresnel factor of eta at normal incidence
    Vec3f f0{0.0f};          // F0 * Specular Tint, in [0, 1]: the factor at normal incidence

    SpecularLayer() = default;
    SpecularLayer(float layer_weight, float ior, float level, const Vec3f& tint) {
        const SpecularLayerIor layer = SpecularLayerIor::of(ior, level);
        if (layer.eta == 1.0f || !(layer_weight > 0.0f)) return;
        weight = layer_weight;
        eta = layer.eta;
        f0_real = f0_from_ior(eta);
        f0 = vmin(vmax(tint * layer.f0, Vec3f(0.0f)), Vec3f(1.0f));
    }

    bool present() const { return weight > 0.0f; }

    // Where a Fresnel factor F lies between the real one at normal incidence and 1, in
    // [0, 1] (NaN to 0, as Cycles' saturatef).
    float interpolation(float f) const {
        const float s = (f - f0_real) / (1.0f - f0_real);
        return s > 0.0f ? std::min(s, 1.0f) : 0.0f;
    }

    // The Fresnel factor for light reflected about a microfacet at cosine `cos_hi` to the
    // view: F0 * tint mixed toward 1 by where the real factor lies (Cycles' generalized
    // Schlick Fresnel with a negative exponent). With a white tint and level 0.5 it is the
    // real dielectric factor.
    Vec3f fresnel(float cos_hi) const {
        const float s = interpolation(fresnel_dielectric(cos_hi, 1.0f / eta));
        return f0 + (Vec3f(1.0f) - f0) * s;
    }

    // Its cosine-weighted hemispherical average, for Multiscatter GGX's F_avg: Cycles'
    // fit of the dielectric average (fresnel_dielectric_Fss, eta > 1), interpolated as above.
    Vec3f fresnel_average() const {
        const float average = eta < 1.0f ? 0.997118f + eta * (0.1014f - eta * (0.965241f + eta * 0.130607f))
                                         : (eta - 1.0f) / (4.08567f + 1.00071f * eta);
        const float s = interpolation(average);
        return f0 + (Vec3f(1.0f) - f0) * s;
    }

    // Multiscatter GGX's factor on the layer's lobe at `roughness`, seen at cosine `mu`.
    Vec3f multiscatter_scale(float roughness, float mu) const {
        return ggx_multiscatter_scale(roughness, mu, fresnel_average());
    }

    // The weight left to the base below the layer seen from a direction at cosine `mu` to
    // the shading normal: 1 minus the largest channel of the layer's estimated albedo
    // f0 + (1 - f0) S (Cycles' bsdf_microfacet_estimate_albedo). With Multiscatter GGX
    // (`multiscatter_scale`: the lobe's factor at (roughness, mu), RoughLobes::layer_scale;
    // null without it) the albedo carries the lobe's Fresnel darkening, scale * E, but not
    // its energy gain 1 / E (Cycles' closure weight holds the one and not the other).
    float base_weight(float roughness, float mu, const Vec3f* multiscatter_scale) const {
        const float s = GgxSpecularLayerTable::get().mean_interpolation(roughness, mu, eta);
        Vec3f albedo = f0 + (Vec3f(1.0f) - f0) * s;
        if (multiscatter_scale) {
            const float e = GgxAlbedoTable::get().directional(roughness, mu);
            if (e > 0.0f) albedo = albedo * *multiscatter_scale * e;
        }
        const float left = 1.0f - max_component(albedo);
        return left > 0.0f ? std::min(left, 1.0f) : 0.0f;
    }
};

}  // namespace tandem
