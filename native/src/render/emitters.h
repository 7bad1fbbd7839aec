// Emissive triangles as light sources, as Cycles samples mesh lights: every shading point
// that lights itself by the lights (diffuse and rough points) also draws one point on the
// scene's emissive triangles, a triangle picked in proportion to its power (area times
// emitted radiance) and a point uniformly on it, and traces one shadow ray to it. The
// rays those points sample (GI bounces, rough reflections and refractions) then add
// nothing when they hit an emitter, which that shadow ray already counted (PathVertex::
// emitters_sampled): every path counts an emitter's light once, by one route. Camera rays
// and ideal (roughness 0) reflections and refractions, whose vertex draws no sample,
// still see emitters as they did, and so does every ray for a material whose emission is
// not sampled (Cycles' Emission Sampling "None"). Emitters emit on both sides, as
// Cycles' mesh lights.
#pragma once

#include <cstdint>
#include <vector>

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

// The sample streams of emitter sampling: a light index no light has.
constexpr std::uint32_t kEmitterStream = 0xFFFFFFFFu;

class EmitterTable {
public:
    EmitterTable() = default;
    // The triangles of the emissive materials sampled as lights that have area and emit.
    EmitterTable(const Scene& scene, const ShadingInputs& shading);

    bool empty() const { return triangles_.empty(); }
    std::size_t size() const { return triangles_.size(); }

    // A point on the emitters seen from `origin`, from (u1, u2) in [0, 1)^2 (u1 picks the
    // triangle and, rescaled, places the point with u2); false where it adds nothing (the
    // point lies in the origin's own plane).
    bool sample(const Scene& scene, const Vec3f& origin, float u1, float u2, EmitterSample& out) const;

private:
    std::vector<std::uint32_t> triangles_;
    std::vector<double> cumulative_;  // power up to and including each triangle, the last one the total
    std::vector<Vec3f> radiance_;     // per triangle: its material's emitted radiance
    std::vector<float> area_density_;  // per triangle: the probability per unit area of a point on it
};

}  // namespace tandem
