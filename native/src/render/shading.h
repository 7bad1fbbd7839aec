// What the integrator needs to shade a hit: materials, lights and the world.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "../core/vec.h"
#include "lights.h"
#include "microfacet.h"
#include "normal_map.h"
#include "scatter.h"
#include "specular_layer.h"
#include "texture.h"

namespace tandem {

// The surface model: Cycles' Principled BSDF without its coat, sheen and subsurface. A mix
// of a Lambertian base under a dielectric specular layer (specular_layer.h), metal and
// dielectric glass after the Metallic and Transmission weights, plus emission, all scaled
// by Alpha; the rest, 1 - Alpha, is a transparent pass-through (Cycles' Transparent BSDF).
// Metal, glass and the specular layer of roughness 0 are the paper's ideal mirror and
// glass; rough ones are GGX lobes (rough_lobes.h).
// The largest IOR a material takes (Blender's IOR socket's range).
constexpr float kMaxIor = 1000.0f;

struct Material {
    Vec3f base_color{0.8f, 0.8f, 0.8f};  // linear RGB: diffuse albedo, metal tint, glass tint
    float metallic = 0.0f;               // weight of the metal lobe
    float transmission = 0.0f;           // weight of the glass lobe among the non-metal part
    float ior = 1.45f;                   // glass and specular layer index of refraction (Blender 3's default; 4+: 1.5)
    float roughness = 0.0f;              // of metal, glass and the specular layer (GGX alpha = roughness^2)
    float alpha = 1.0f;                  // opacity: the weight of everything but the pass-through
    // Cycles' "Multiscatter GGX": the rough metal and glass lobes get back the light that
    // bounces between their microfacets (ggx_albedo.h). Off: Cycles' single-scatter "GGX".
    bool multiscatter = false;
    // The specular layer over the base: its F0 is that of `ior` times 2 * level (Cycles'
    // Specular IOR Level; 0 removes the layer, as Tandem's default; Blender's is 0.5), times
    // the tint.
    float specular_ior_level = 0.0f;
    Vec3f specular_tint{1.0f, 1.0f, 1.0f};
    Vec3f emission{0.0f, 0.0f, 0.0f};    // emitted radiance (colour * strength), before alpha
    // Its triangles are sampled as lights (emitters.h; Cycles' Emission Sampling other than
    // None). Off: only rays that hit them see their light.
    bool emission_sampled = true;
    // Index into ShadingInputs::textures of an image on the base colour (which then
    // multiplies it), or -1.
    std::int32_t base_color_texture = -1;
    // Images on factor inputs (indices into ShadingInputs::textures, or -1): where one is
    // given its value at the hit replaces the input's (ShadingInputs::material_at).
    std::int32_t roughness_texture = -1, metallic_texture = -1, transmission_texture = -1, alpha_texture = -1;
    // An image on the Emission Color (an index into ShadingInputs::textures, or -1): it
    // multiplies `emission` (then the strength alone) at each hit, as the base colour's.
    std::int32_t emission_texture = -1;
    // Textures on the IOR, the Specular IOR Level and the Emission Strength (indices into
    // ShadingInputs::textures, or -1): their value at the hit replaces the input's (IOR
    // clamped to [1, 1000], the level to >= 0), and the strength multiplies `emission`.
    std::int32_t ior_texture = -1, specular_ior_level_texture = -1, emission_strength_texture = -1;
    // A tangent-space Normal Map node on the Normal input (normal_map.h): the image it
    // reads (an index into ShadingInputs::textures, or -1) and its Strength.
    std::int32_t normal_map_texture = -1;
    float normal_map_strength = 1.0f;
    // A Bump node on the Normal input (over the normal map, where its Normal is one): the
    // texture its Height reads (an index into ShadingInputs::textures, or -1), its
    // Strength (>= 0; above 1 the tilt is extrapolated, as in Cycles) and its Distance
    // (negated by Invert), in world units per unit of height.
    std::int32_t bump_texture = -1;
    float bump_strength = 1.0f;
    float bump_distance = 0.0f;
    // Cycles' Bump Map Correction (on by default): the specular lobes take a shading normal
    // turned toward the geometric one where their mirror image of the view would leave
    // the surface too low (valid_specular_normal); the diffuse base keeps it as it is.
    bool bump_map_correction = true;

    // Lobe weights. With alpha 1 each is exactly what it was before alpha existed
    // (x * 1.0f == x), so opaque scenes render bit for bit as they did.
    float diffuse_weight() const { return alpha * (1.0f - metallic) * (1.0f - transmission); }
    float metal_weight() const { return alpha * metallic; }
    float glass_weight() const { return alpha * (1.0f - metallic) * transmission; }
    float transparency() const { return 1.0f - alpha; }
    // The layer lies over the whole base part (diffuse_weight), whatever the base colour:
    // over black it is a glossy plastic.
    // What the inputs above imply, kept so a hit need not recompute it: set once they are
    // all set (ShadingInputs::prepare, which RenderJob calls).
    void prepare() { layer_ = SpecularLayer(diffuse_weight(), ior, specular_ior_level, specular_tint); }
    const SpecularLayer& specular_layer() const { return layer_; }
    Vec3f emitted() const { return emission * alpha; }

    bool is_diffuse() const {
        return diffuse_weight() > 0.0f && (base_color_texture >= 0 || max_component(base_color) > 0.0f);
    }
    bool has_specular_layer() const { return specular_layer().present(); }
    bool is_specular() const { return metal_weight() > 0.0f || glass_weight() > 0.0f || has_specular_layer(); }
    // Specular lobes that are GGX lobes rather than deltas (Cycles' threshold).
    bool is_rough() const { return is_specular() && ggx_alpha2(roughness) > kSingularGgxAlpha2; }
    // A diffuse base darkened by its specular layer (which needs the layer's table).
    bool is_layered_diffuse() const { return is_diffuse() && has_specular_layer(); }
    // Rough lobes with multiscatter energy compensation (each needs its albedo table).
    bool is_multiscatter_metal() const { return multiscatter && is_rough() && metal_weight() > 0.0f; }
    bool is_multiscatter_glass() const { return multiscatter && is_rough() && glass_weight() > 0.0f; }
    bool is_multiscatter_specular_layer() const { return multiscatter && is_rough() && has_specular_layer(); }
    bool is_transparent() const { return alpha < 1.0f; }
    bool is_emissive() const { return alpha > 0.0f && max_component(emission) > 0.0f; }
    // The normal of the specular lobes at shading normal `ns`, geometric normal `ng` (both
    // facing the ray) and unit view direction `wi`; `ns` itself for flat shading (ns == ng).
    Vec3f specular_normal(const Vec3f& ng, const Vec3f& wi, const Vec3f& ns) const {
        return bump_map_correction && !(ns == ng) ? valid_specular_normal(ng, wi, ns) : ns;
    }
    // That normal where wi lies above it, else `ng` (bump map correction off, or a normal
    // that leans past the view): what the rough lobes and the layer's darkening take.
    Vec3f specular_lobe_normal(const Vec3f& ng, const Vec3f& wi, const Vec3f& ns) const {
        const Vec3f n = specular_normal(ng, wi, ns);
        return dot(n, wi) > 0.0f ? n : ng;
    }
    bool is_sampled_emitter() const { return emission_sampled && is_emissive(); }
    // A normal map or a bump turns the shading normal away from the interpolated one.
    bool perturbs_normal() const { return normal_map_texture >= 0 || bump_texture >= 0; }
    // Whether an input is read from an image at each hit (so this material's values and
    // the predicates above hold only once ShadingInputs::material_at has read them).
    bool has_factor_textures() const {
        return roughness_texture >= 0 || metallic_texture >= 0 || transmission_texture >= 0 || alpha_texture >= 0 ||
               emission_texture >= 0 || ior_texture >= 0 || specular_ior_level_texture >= 0 ||
               emission_strength_texture >= 0;
    }

private:
    SpecularLayer layer_;  // prepare()
};

// The tint of one crossing of a glass surface: the square root of the base colour, as
// Cycles' Principled BSDF applies it, so light through a pane (in and out) takes on the
// base colour itself.
inline Vec3f glass_crossing_tint(const Vec3f& base) {
    return {std::sqrt(std::max(base.x, 0.0f)), std::sqrt(std::max(base.y, 0.0f)), std::sqrt(std::max(base.z, 0.0f))};
}

struct ShadingInputs {
    std::vector<Material> materials;               // at least one
    std::vector<std::uint32_t> triangle_material;  // one per triangle, indexes `materials`
    std::vector<Light> lights;
    Vec3f world_color{0.05f, 0.05f, 0.05f};  // background radiance for rays that miss
    // Shading normals at the 3 corners of every triangle (Blender's corner normals: smooth,
    // flat or custom), or empty for flat shading with the geometric normal.
    std::vector<Vec3f> corner_normals;
    std::vector<Texture> textures;
    // UV at the 3 corners of every triangle (u, v pairs), or empty: only given when a
    // material has a texture (a scene without textures carries no UVs).
    std::vector<float> corner_uvs;
    // The tangent frame at the 3 corners of every triangle (normal_map.h: MikkTSpace
    // tangent and bitangent of the UV map its normal map reads, turned to world space and
    // scaled as the corner normal was), or empty: only given when a material has a normal
    // map. A corner whose tangent and bitangent are both zero has no frame (its mesh had
    // none to give): the normal map is left out there.
    std::vector<Vec3f> corner_tangents;
    std::vector<Vec3f> corner_bitangents;
    // The 3D texture coordinates at the 3 corners of every triangle (Texture Coordinate's
    // Generated or Object, whichever its material's textures read), or empty: only given
    // when a texture reads them (TextureSource::Coordinates).
    std::vector<Vec3f> corner_coords;
    // Per triangle, its edges p1 - p0 and p2 - p0 in world space: the derivatives of its
    // points along its barycentric coordinates, along which a bump takes its heights'
    // slopes; or empty: only given when a material has a bump.
    std::vector<Vec3f> surface_du, surface_dv;
    // Per triangle, its object's shadow terminator Geometry Offset (terminator.h; Cycles'
    // default 0.1), or empty: 0, no lift, as for flat shading.
    std::vector<float> terminator_offset;

    float terminator_cutoff(std::uint32_t prim) const {
        return terminator_offset.empty() || corner_normals.empty() ? 0.0f : terminator_offset[prim];
    }

    // Derives each material's kept values from its inputs (Material::prepare), and the
    // bounds of each texture a factor reads (Texture::prepare: a pass over its texels,
    // which a texture only on the base colour does not need).
    void prepare() {
        std::vector<bool> on_a_factor(textures.size(), false);
        for (Material& m : materials) {
            m.prepare();
            for (const std::int32_t t :
                 {m.roughness_texture, m.metallic_texture, m.transmission_texture, m.alpha_texture, m.emission_texture,
                  m.ior_texture, m.specular_ior_level_texture, m.emission_strength_texture, m.bump_texture}) {
                if (t >= 0) on_a_factor[static_cast<std::size_t>(t)] = true;
            }
        }
        for (std::size_t t = 0; t < textures.size(); ++t) {
            if (on_a_factor[t]) textures[t].prepare();
        }
    }

    // The point of texture `t`'s source at barycentrics (u, v) of triangle `prim`: its UV
    // as (u, v, 0), or its corner coordinates; the origin without them.
    TexturePoint texture_point(const Texture& t, std::uint32_t prim, double u, double v) const {
        const std::size_t i = 3 * static_cast<std::size_t>(prim);
        const double w = 1.0 - u - v;
        if (t.source == TextureSource::Coordinates) {
            if (corner_coords.empty()) return {};
            const Vec3f& a = corner_coords[i];
            const Vec3f& b = corner_coords[i + 1];
            const Vec3f& c = corner_coords[i + 2];
            return {a.x * w + b.x * u + c.x * v, a.y * w + b.y * u + c.y * v, a.z * w + b.z * u + c.z * v};
        }
        if (corner_uvs.empty()) return {};
        const float* uv = &corner_uvs[2 * i];
        return {uv[0] * w + uv[2] * u + uv[4] * v, uv[1] * w + uv[3] * u + uv[5] * v, 0.0};
    }

    // Texture `index` at barycentrics (u, v) of triangle `prim`.
    Vec3f texture_value(std::int32_t index, std::uint32_t prim, float u, float v) const {
        const Texture& t = textures[static_cast<std::size_t>(index)];
        return t.sample(texture_point(t, prim, u, v));
    }

    // The base colour of material `m` at barycentrics (u, v) of triangle `prim`.
    Vec3f base_color(const Material& m, std::uint32_t prim, float u, float v) const {
        if (m.base_color_texture < 0) return m.base_color;
        // No negative albedo from the nodes after the image (Cycles takes max(color, 0)).
        return m.base_color * vmax(texture_value(m.base_color_texture, prim, u, v), Vec3f(0.0f));
    }

    // Material `m` with its factor textures read at barycentrics (u, v) of triangle `prim`:
    // a material of plain values (clamped to [0, 1], as Blender clamps factor sockets),
    // prepared. `m` must have factor textures. (Out of line, shading.cpp: the hit loops
    // that call it for textured materials stay small for the others.)
    Material material_at(const Material& m, std::uint32_t prim, float u, float v) const;

    // The most a hit on `m` can emit, per channel: Material::emitted with every texture at
    // its upper bound (alpha and the emission colour, the two that scale it, only grow it).
    Vec3f emitted_high(const Material& m) const {
        if (!m.has_factor_textures()) return m.emitted();
        return with_factors(
                   m, [&](std::int32_t t) { return textures[static_cast<std::size_t>(t)].scalar_high; },
                   [&](std::int32_t t) { return textures[static_cast<std::size_t>(t)].color_high; })
            .emitted();
    }

    // Whether `pred` holds for material `m` at some hit, for the predicates a render plan
    // asks (Material::is_diffuse and the rest). Each of those is an "or" of "and"s of
    // conditions in each of which a factor pulls one way (more alpha and less metallic
    // make a diffuse base, more metallic a metal lobe, more roughness a rough one), so if
    // it holds for some values it holds where each factor sits at the bound in favour of
    // one of its "and"s: trying the corners of the box of the textured factors' bounds
    // (2^k for k textures) decides it.
    template <class Pred>
    bool holds_somewhere(const Material& m, Pred&& pred) const {
        if (!m.has_factor_textures()) return pred(m);
        const int textured = (m.roughness_texture >= 0) + (m.metallic_texture >= 0) + (m.transmission_texture >= 0) +
                             (m.alpha_texture >= 0) + (m.emission_texture >= 0) + (m.ior_texture >= 0) +
                             (m.specular_ior_level_texture >= 0) + (m.emission_strength_texture >= 0);
        for (int corner = 0; corner < (1 << textured); ++corner) {
            int bit = 0;
            const auto high = [&] { return ((corner >> bit++) & 1) != 0; };
            const Material at = with_factors(
                m,
                [&](std::int32_t texture) {
                    const Texture& t = textures[static_cast<std::size_t>(texture)];
                    return high() ? t.scalar_high : t.scalar_low;
                },
                [&](std::int32_t texture) {
                    const Texture& t = textures[static_cast<std::size_t>(texture)];
                    return high() ? t.color_high : t.color_low;
                });
            if (pred(at)) return true;
        }
        return false;
    }

    // The shading normal of material `m` at barycentrics (u, v) of triangle `prim`, where
    // `facing` is the unit geometric normal on the side the ray came from, `backfacing`
    // whether that is the triangle's back: the interpolated normal turned to that side
    // (shading_normal), or where `m` has a normal map, the map's normal about it, turned
    // as the triangle is (Cycles: negated on back faces, not per direction).
    // With a bump, that normal (or the map's) tilted by the slope of its heights.
    Vec3f surface_normal(const Material& m, std::uint32_t prim, float u, float v, const Vec3f& facing,
                         bool backfacing) const {
        if (!m.perturbs_normal()) return shading_normal(prim, u, v, facing);
        return perturbed_normal(m, prim, u, v, facing, backfacing);
    }

    // surface_normal's normal map and bump (out of line, shading.cpp, as material_at).
    Vec3f perturbed_normal(const Material& m, std::uint32_t prim, float u, float v, const Vec3f& facing,
                           bool backfacing) const;

    // The shading normal at barycentrics (u, v), turned to the side of `facing`.
    Vec3f shading_normal(std::uint32_t prim, float u, float v, const Vec3f& facing) const {
        if (corner_normals.empty()) return facing;
        const std::size_t i = 3 * static_cast<std::size_t>(prim);
        Vec3f n = normalize(corner_normals[i] * (1.0f - u - v) + corner_normals[i + 1] * u + corner_normals[i + 2] * v);
        if (!all_finite(n) || dot(n, n) == 0.0f) return facing;
        return dot(n, facing) < 0.0f ? -n : n;
    }

private:
    Vec3f mapped_normal(const Material& m, std::uint32_t prim, float u, float v, const Vec3f& facing,
                        bool backfacing) const;
    Vec3f bumped_normal(const Material& m, std::uint32_t prim, float u, float v, const Vec3f& normal) const;

    // `m` with each textured factor set to value(texture index), in the order roughness,
    // metallic, transmission, alpha, IOR, specular IOR level, and its emission times
    // color(texture index) and value(strength texture) where those are textured;
    // the result has no such textures and is prepared.
    template <class Value, class Color>
    static Material with_factors(const Material& m, Value&& value, Color&& color) {
        Material out = m;
        // The value clamped to [low, high] (NaN to low).
        const auto read = [&](std::int32_t& texture, float& factor, float low, float high) {
            if (texture < 0) return;
            const float x = value(texture);
            factor = x >= low ? std::min(x, high) : low;
            texture = -1;
        };
        read(out.roughness_texture, out.roughness, 0.0f, 1.0f);
        read(out.metallic_texture, out.metallic, 0.0f, 1.0f);
        read(out.transmission_texture, out.transmission, 0.0f, 1.0f);
        read(out.alpha_texture, out.alpha, 0.0f, 1.0f);
        read(out.ior_texture, out.ior, 1.0f, kMaxIor);
        read(out.specular_ior_level_texture, out.specular_ior_level, 0.0f, std::numeric_limits<float>::max());
        if (out.emission_texture >= 0) {
            // No negative emission from a negative texel (which Tandem does not model).
            out.emission = out.emission * vmax(color(out.emission_texture), Vec3f(0.0f));
            out.emission_texture = -1;
        }
        if (out.emission_strength_texture >= 0) {
            float strength = 0.0f;
            read(out.emission_strength_texture, strength, 0.0f, std::numeric_limits<float>::max());
            out.emission = out.emission * strength;
        }
        out.prepare();
        return out;
    }
};

}  // namespace tandem
