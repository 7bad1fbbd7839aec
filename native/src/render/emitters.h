// Emissive triangles as light sources, as Cycles samples mesh lights: every shading point
// that lights itself by the lights (diffuse and rough points) also draws one point on the
// scene's emissive triangles, a triangle picked in proportion to its power (area times
// emitted radiance) and a point uniformly on it, and traces one shadow ray to it. The
// rays those points sample (GI bounces, rough reflections and refractions) that hit an
// emitter add its light too, and the two estimates are weighted against each other by
// the balance heuristic (multiple importance sampling: each by its density over the sum of
// both, PathVertex::bsdf_pdf and EmitterTable::density), so every path counts an
// emitter's light once, and a narrow lobe finds a large emitter by its own rays. Camera
// rays and ideal (roughness 0) reflections and refractions, whose vertex draws no sample,
// see emitters with their full weight, and so does every ray for a material whose
// emission is not sampled (Cycles' Emission Sampling "None"). Emitters emit on both
// sides, as Cycles' mesh lights.
#pragma once

#include <cstdint>
#include <vector>

#include "../core/ray.h"
#include "../core/vec.h"
#include "../scene/scene.h"
#include "lights.h"
#include "shading.h"

namespace tandem {

// One point drawn on the emitters for a shading point.
struct EmitterSample {
    Vec3f to_emitter;  // shadow-ray direction to the point (t in [0, kShadowRayEnd])
    Vec3f radiance;    // what the point emits toward the shading point
    // 1 / (the sample's density per solid angle at the shading point): cos_e / (d^2 p_area).
    float inverse_density = 0.0f;
};

// The sample streams of emitter sampling: light indices no light has. One picks the
// triangle (two numbers of 24 bits, so that millions of triangles each get their share),
// the other places the point on it.
constexpr std::uint32_t kEmitterPickStream = 0xFFFFFFFFu;
constexpr std::uint32_t kEmitterPointStream = 0xFFFFFFFEu;

class EmitterTable {
public:
    EmitterTable() = default;
    // The triangles of the emissive materials sampled as lights that have area and emit.
    EmitterTable(const Scene& scene, const ShadingInputs& shading);

    bool empty() const { return triangles_.empty(); }
    std::size_t size() const { return triangles_.size(); }

    // A point on the emitters seen from `origin`: `pick` in [0, 1) chooses the triangle,
    // (u1, u2) in [0, 1)^2 the point on it; false where it adds nothing (the point lies in
    // the origin's own plane).
    bool sample(const Scene& scene, const Vec3f& origin, double pick, float u1, float u2, EmitterSample& out) const;

    // The density per solid angle with which sample() draws the point where `ray` hits
    // triangle `prim` at t, seen from the ray's origin; 0 if the triangle is not in the table.
    float density(const Scene& scene, std::uint32_t prim, const Ray& ray, float t) const;

private:
    std::vector<std::uint32_t> triangles_;  // ascending
    std::vector<double> cumulative_;  // power up to and including each triangle, the last one the total
    std::vector<Vec3f> radiance_;     // per triangle: its material's emitted radiance
    std::vector<double> area_density_;  // per triangle: the probability per unit area of a point on it
    // Emitters whose alpha or emission comes from a texture: their power above is taken at
    // the textures' largest values, and a sample's radiance at the point drawn.
    const ShadingInputs* shading_ = nullptr;  // set when some emitter has such a texture
    std::vector<std::uint32_t> material_;     // per triangle, with shading_
};

}  // namespace tandem
