// The rough metal, glass and specular layer of a Material at one hit, over one GGX distribution
// (microfacet.h), as Cycles' Principled BSDF mixes them: metal of weight Alpha * Metallic
// (Material::metal_weight) with Schlick's Fresnel from F0 = the base colour clamped to [0, 1]
// (Cycles' F82-tint model with the default white Specular Tint), and glass of weight
// Alpha * (1 - Metallic) * Transmission with the dielectric Fresnel factor, reflecting
// white and refracting tinted by the square root of the base colour per crossing (as
// Tandem's ideal glass does, and Cycles), and the specular layer over the base
// (specular_layer.h), reflecting only. With Multiscatter GGX (Material::multiscatter)
// each lobe is scaled, per hit, by the energy its single scattering loses (ggx_albedo.h),
// as Cycles scales it. The integrator evaluates them for light directions (next-event estimation) and samples one
// microfacet normal per hit, about which it reflects (and, for glass, refracts) one child
// ray each.
#pragma once

#include "../core/vec.h"
#include "ggx_albedo.h"
#include "microfacet.h"
#include "scatter.h"
#include "shading.h"

namespace tandem {

struct RoughLobes {
    Vec3f n;             // shading normal on the side the ray came from (wi above it)
    Vec3f ng;            // geometric normal on that side
    Vec3f wi;            // unit, back along the ray
    float alpha = 0.0f;   // GGX alpha (roughness^2; not the Principled Alpha)
    float alpha2 = 0.0f;  // and its square
    float metal = 0.0f;   // lobe weights (Material::metal_weight, glass_weight)
    float glass = 0.0f;
    Vec3f f0;             // metal reflectance at normal incidence: the base colour in [0, 1]
    Vec3f metal_scale{1.0f};  // multiscatter energy compensation of the metal lobe (1: none)
    Vec3f glass_scale{1.0f};  // and of the glass lobe
    SpecularLayer layer;      // the specular layer over the base (weight 0: none)
    Vec3f layer_scale{1.0f};  // and its multiscatter compensation
    Vec3f glass_tint;     // glass refraction tint per crossing (glass_crossing_tint)
    float eta_i = 1.0f;   // n_near / n_far (Tandem's refract and fresnel_dielectric convention)
    float g1_i = 1.0f;    // Smith's G1 of wi, for pdf

    // The lobes of material `m` (rough: Material::is_rough) at a hit of a ray with unit
    // direction `d`; `ng` and `ns` face the ray, `base` is the base colour there. The lobes
    // take the material's specular normal (Material::specular_normal); one that wi still
    // lies below (bump map correction off) gives way to ng.
    static RoughLobes at(const Material& m, const Vec3f& base, const Vec3f& d, const Vec3f& ng, const Vec3f& ns,
                         bool entering) {
        RoughLobes lobes;
        lobes.wi = -d;
        lobes.ng = ng;
        lobes.n = m.specular_lobe_normal(ng, lobes.wi, ns);
        lobes.alpha = ggx_alpha(m.roughness);
        lobes.alpha2 = lobes.alpha * lobes.alpha;
        lobes.metal = m.metal_weight();
        lobes.glass = m.glass_weight();
        lobes.f0 = vmax(vmin(base, Vec3f(1.0f)), Vec3f(0.0f));
        if (m.is_multiscatter_metal()) {
            // Cycles takes the view cosine to the shading normal, and F_avg of its F82-tint
            // Fresnel with a white tint: Schlick's average.
            lobes.metal_scale =
                ggx_multiscatter_scale(m.roughness, dot(lobes.n, lobes.wi), schlick_fresnel_average(lobes.f0));
        }
        lobes.glass_tint = glass_crossing_tint(base);
        lobes.eta_i = entering ? 1.0f / m.ior : m.ior;
        if (m.is_multiscatter_glass()) {
            // Cycles' lookup takes the relative IOR n_far / n_near, and the transmission tint for F_avg.
            lobes.glass_scale =
                ggx_glass_multiscatter_scale(m.roughness, dot(lobes.n, lobes.wi), 1.0f / lobes.eta_i, lobes.glass_tint);
        }
        lobes.g1_i = 1.0f / (1.0f + ggx_lambda(lobes.alpha2, dot(lobes.n, lobes.wi)));
        lobes.layer = m.specular_layer();
        if (m.is_multiscatter_specular_layer()) {
            lobes.layer_scale = lobes.layer.multiscatter_scale(m.roughness, dot(lobes.n, lobes.wi));
        }
        return lobes;
    }

    // Reflectance of the lobes for light reflected about a microfacet of cosine `cos_hi` to
    // wi: of the opaque ones (metal, the specular layer) and of glass, each where asked.
    Vec3f reflectance(float cos_hi, bool opaque_lobes = true, bool glass_lobe = true) const {
        Vec3f r(0.0f);
        if (opaque_lobes && metal > 0.0f) r = schlick_fresnel(f0, cos_hi) * metal_scale * metal;
        if (glass_lobe && glass > 0.0f) r += glass_scale * (glass * fresnel_dielectric(cos_hi, eta_i));
        if (opaque_lobes && layer.present()) r += layer.fresnel(cos_hi) * layer_scale * layer.weight;
        return r;
    }

    // The BSDF (no cosine) for light arriving from unit direction wo, on either side: of the
    // opaque lobes and of glass (whose reflection and refraction are one lobe), each where asked.
    Vec3f eval(const Vec3f& wo, bool opaque_lobes = true, bool glass_lobe = true) const {
        float cos_hi = 1.0f;
        if (dot(n, wo) > 0.0f) {
            const float f = ggx_reflection(alpha2, n, wi, wo, cos_hi);
            return f > 0.0f ? reflectance(cos_hi, opaque_lobes, glass_lobe) * f : Vec3f(0.0f);
        }
        if (!(glass > 0.0f) || !glass_lobe) return Vec3f(0.0f);
        const float f = ggx_refraction(alpha2, n, wi, wo, 1.0f / eta_i, cos_hi);
        if (!(f > 0.0f)) return Vec3f(0.0f);
        return glass_scale * glass_tint * (glass * (1.0f - fresnel_dielectric(cos_hi, eta_i)) * f);
    }

    // Straight through a boundary of relative IOR ~1 the refraction is a delta (of weight 1 - F).
    bool refracts_straight() const { return std::fabs(eta_i - 1.0f) < kStraightRefractionEta; }

    // The density per solid angle with which a child of these lobes leaves along unit wo:
    // reflected about a visible normal (above n) or, for glass, refracted (below), 0 where
    // no normal sends it there (or the refraction is a delta). The visible normals' density
    // D_vis(h) = G1(wi) (wi.h) D(h) / cos_i, times the Jacobian of h to wo: 1 / (4 wo.h)
    // for reflection, eta_t^2 |wo.h| / (wi.h + eta_t wo.h)^2 for refraction (Walter et al.
    // 2007, eqs. 14 and 17). 0 on the wrong side of the geometric normal, which the children
    // never take (a light sample there is lit by light sampling alone).
    float pdf(const Vec3f& wo) const {
        const float cos_i = dot(n, wi);
        if (!(cos_i > 0.0f)) return 0.0f;
        const float g1 = g1_i;
        if (dot(n, wo) > 0.0f) {
            if (!(dot(ng, wo) > 0.0f)) return 0.0f;  // reflect_about loses what leaves below the surface
            const Vec3f h = normalize(wi + wo);
            if (!(dot(h, wi) > 0.0f)) return 0.0f;
            return g1 * ggx_distribution(alpha2, dot(n, h)) / (4.0f * cos_i);
        }
        if (!(glass > 0.0f) || refracts_straight() || !(dot(ng, wo) < 0.0f)) return 0.0f;  // as refract_about
        const float eta_t = 1.0f / eta_i;
        const Vec3f half = -(wi + wo * eta_t);
        const float len2 = dot(half, half);
        if (!(len2 > 0.0f)) return 0.0f;
        Vec3f h = half / std::sqrt(len2);
        if (dot(h, n) < 0.0f) h = -h;
        const float cos_hi = dot(h, wi), cos_ho = dot(h, wo);
        if (!(cos_hi > 0.0f) || !(cos_ho < 0.0f)) return 0.0f;
        return g1 * cos_hi * ggx_distribution(alpha2, dot(n, h)) / cos_i * eta_t * eta_t * -cos_ho / len2;
    }

    // The microfacet normal that sample point (u1, u2) picks.
    Vec3f sample_normal(float u1, float u2) const {
        return sample_ggx_visible_normal(n, wi, alpha, u1, u2);
    }

    // Reflection of wi about microfacet normal h: direction and weight F * G2 / G1; false
    // where the direction leaves below the surface (that light is lost, as in Cycles).
    bool reflect_about(const Vec3f& h, Vec3f& dir, Vec3f& weight) const {
        const float cos_hi = dot(h, wi);
        if (!(cos_hi > 0.0f)) return false;
        dir = h * (2.0f * cos_hi) - wi;
        const float cos_o = dot(n, dir);
        if (!(cos_o > 0.0f) || !(dot(ng, dir) > 0.0f)) return false;
        weight = reflectance(cos_hi) * ggx_sampled_weight(alpha2, dot(n, wi), cos_o);
        return true;
    }

    // Refraction of wi through microfacet normal h (glass only): direction and weight
    // (1 - F) * tint * G2 / G1; false under total internal reflection or where the
    // direction does not leave below the surface.
    bool refract_about(const Vec3f& h, Vec3f& dir, Vec3f& weight) const {
        if (!(glass > 0.0f)) return false;
        const float cos_hi = dot(h, wi);
        if (!(cos_hi > 0.0f) || !refract(-wi, h, eta_i, dir)) return false;
        const float cos_o = dot(n, dir);
        if (!(cos_o < 0.0f) || !(dot(ng, dir) < 0.0f)) return false;
        const float g = refracts_straight() ? 1.0f : ggx_sampled_weight(alpha2, dot(n, wi), -cos_o);
        weight = glass_scale * glass_tint * (glass * (1.0f - fresnel_dielectric(cos_hi, eta_i)) * g);
        return true;
    }
};

}  // namespace tandem
