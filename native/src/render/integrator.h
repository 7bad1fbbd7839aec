// The tile integrator: Whitted-style ideal reflection and refraction, GGX rough
// reflection and refraction (one sampled child each), lights (point, spot, sun, area) with
// one sampled shadow ray per light and diffuse or rough point, ambient occlusion, diffuse
// GI bounces and alpha pass-throughs, traced as wavefronts. One sample pass of a tile
// traces all camera rays together (8x8 bundles), then, level by level, all shadow rays,
// all AO rays and the next level's secondary and GI rays, each wave a single batch of one
// ray type that the RayDispatcher routes to its tree and packet size.
//
// Every wave keeps a canonical order (the parents' order, reflection children before
// refraction children before pass-through children), and every pixel adds its
// contributions in that order whatever route a ray took, so the image does not depend on
// the strategy, the thread count or the tile size: only the trace route of a ray depends
// on those.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "../core/ray.h"
#include "../scene/scene.h"
#include "ao_rays.h"
#include "camera.h"
#include "dispatch.h"
#include "emitters.h"
#include "normal_map.h"
#include "render_plan.h"
#include "rough_lobes.h"
#include "sample_batch.h"
#include "sampler.h"
#include "settings.h"
#include "shading.h"

namespace tandem {

struct TileRect {
    std::uint32_t x = 0, y = 0, w = 0, h = 0;
};

// Which lights' shapes a ray sees (light_seen): a camera ray those seen by the camera, an
// ideal reflection or refraction those lighting glossy or transmission, with full weight;
// a rough point's sampled reflection or refraction those of them with Multiple Importance
// on, weighted against the light sample its vertex drew (the balance heuristic); a GI ray
// none, its diffuse vertex lit itself by light sampling (no light is counted twice).
enum class LightsSeen : std::uint8_t { None, Camera, Glossy, Transmission, SampledGlossy, SampledTransmission };

// The path a ray of a wave extends.
struct PathVertex {
    Vec3f throughput;         // what the path's radiance is multiplied by
    std::uint32_t pixel = 0;  // within the tile
    std::uint32_t key = 0;    // path identity: picks its sample streams
    std::uint8_t specular_depth = 0;
    std::uint8_t diffuse_depth = 0;
    std::uint8_t transparent_depth = 0;  // alpha surfaces passed through
    // A camera ray, or its continuation through alpha surfaces: what it finds covers the
    // film (alpha), and with a transparent film the sky behind it is left out. Its
    // throughput is grey (a product of 1 - alpha factors).
    std::uint8_t camera_line = 0;
    // A camera-line path that has not yet met the surface its depth and normal passes come
    // from (add_line_passes).
    std::uint8_t passes_pending = 0;
    // The density per solid angle with which the vertex this ray left sampled its
    // direction, where that vertex also lit itself by light and emitter samples (a diffuse
    // or rough point): an emitter the ray hits adds its light weighted against that
    // vertex's emitter sample (multiple importance sampling, the balance heuristic;
    // emitters.h), and so do the lights it sees (LightsSeen). 0: the vertex sampled
    // nothing (a camera ray, an ideal reflection or refraction), what the ray sees counts
    // with its full weight.
    float bsdf_pdf = 0.0f;
    LightsSeen lights_seen = LightsSeen::None;
};

// Rays of one type traced as one batch, with their paths, in canonical order.
struct Wave {
    RayType type = RayType::Primary;
    std::vector<Ray> rays;
    std::vector<PathVertex> paths;
    std::vector<std::uint8_t> coherent;        // per ray: part of a coherent bundle
    std::vector<std::uint32_t> bundle_starts;  // first ray of each coherent 64-ray bundle, ascending
    std::vector<Hit> hits;

    void clear(RayType wave_type);
    void push(const Ray& ray, const PathVertex& path) {
        rays.push_back(ray);
        paths.push_back(path);
        coherent.push_back(0);
    }
    std::size_t size() const { return rays.size(); }
};

// Where on its triangle a shading point lies (for its shadow rays' terminator lift).
struct SurfaceSpot {
    std::uint32_t prim = 0;
    float u = 0.0f, v = 0.0f;  // barycentrics (of vertices 1 and 2)
};

// A rough metal or glass point to light: each light is sampled on the side it lies on.
struct GlossyPoint {
    Vec3f position;  // on the surface (shadow rays start offset to the light's side)
    SurfaceSpot spot;
    // Interpolated, before any normal map, on the side the ray came from (the lobes' normal
    // may be mapped and turned): what shadow rays lift from and lights are rejected by.
    Vec3f shading_normal;
    RoughLobes lobes;
    PathVertex path;
    std::uint8_t coherent = 0;  // the ray that found it was coherent
    // Its reflection side is lit by the shadow rays of the diffuse point of the same hit
    // (ShadePoint::glossy), which are the rays it would trace.
    std::uint8_t lit_with_diffuse = 0;

    // Whether light from unit direction `wo` may reach the lobes: not where the lobes'
    // normal and the smooth surface put it on different sides (Cycles' bump_shadowing_term
    // on evaluation; normal_map.h), so no light leaks through opaque geometry into a
    // mapped or turned lobe.
    bool lit_from(const Vec3f& wo) const {
        return !(dot(shading_normal, wo) * dot(shading_normal, lobes.n) * dot(lobes.n, wo) < 0.0f);
    }
};

// A diffuse surface point to light: by the lights, by AO, by a GI bounce.
struct ShadePoint {
    Vec3f position;        // hit point on the surface
    SurfaceSpot spot;
    Vec3f origin;          // hit point, offset to the side the ray came from
    Vec3f normal;          // geometric normal on that side
    Vec3f shading_normal;  // on the same side
    // The interpolated normal before the material's normal map (shading_normal where it
    // has none), and whether the map's shadowing fades toward its horizon (Bump Map
    // Correction): what bump_shadowing weighs the light by, and shadow rays lift from.
    Vec3f smooth_normal;
    bool soften_bumps = true;
    Vec3f weight;          // path throughput * diffuse albedo
    PathVertex path;
    std::uint8_t coherent = 0;  // the ray that found it was coherent
    // The rough lobes of the same hit that its shadow rays light too (an index into
    // TileScratch::glossy_points), or -1.
    std::int32_t glossy = -1;

    // The factor of the diffuse light from `dir` (toward the light, any length) that a
    // normal map leaves (normal_map.h: bump_shadowing); 1 without one.
    float bump_shadowing(const Vec3f& dir) const {
        if (smooth_normal == shading_normal) return 1.0f;
        return tandem::bump_shadowing(smooth_normal, shading_normal, normalize(dir), soften_bumps);
    }
};

// Occlusion rays of one kind (shadow or AO) traced as one batch, and how much light each
// lets through.
struct OcclusionBatch {
    std::vector<Ray> rays;
    std::vector<std::uint8_t> coherent;
    std::vector<std::uint8_t> crossings;  // alpha surfaces each ray may still cross
    std::vector<std::uint8_t> blocked;    // what the any-hit query found
    // Per ray: 1 if nothing blocks it, else 0, or, past alpha surfaces (transparent
    // shadows), the product of their 1 - alpha.
    std::vector<float> through;

    void clear() {
        rays.clear();
        coherent.clear();
        crossings.clear();
    }
    // A ray from a vertex of `path`: it may cross what the path's transparent bounces left.
    void push(const Ray& ray, std::uint8_t is_coherent, const PathVertex& path) {
        rays.push_back(ray);
        coherent.push_back(is_coherent);
        crossings.push_back(crossings_left(path));
    }
    static std::uint8_t crossings_left(const PathVertex& path) {
        return static_cast<std::uint8_t>(kMaxTransparentBounces - path.transparent_depth);
    }
    std::size_t size() const { return rays.size(); }
};

// A tile's sums of the render passes besides Combined (rows bottom-up, as the tile's
// RGBA); a pass that is off has an empty buffer and is not computed.
struct PassSums {
    std::vector<float> depth;   // 1 per pixel: the first sample's depth (set, not summed)
    std::vector<float> normal;  // 3 per pixel: sum of the first hits' shading normals
    std::vector<float> ao;      // 1 per pixel: sum of the first hits' unoccluded fractions
};

// Buffers a worker reuses from one tile pass to the next.
struct TileScratch {
    TileRect order_rect;                   // the tile size ray_pixel was made for
    std::vector<std::uint32_t> ray_pixel;  // pixel (within the tile) of each camera ray
    SampleBatch jitter;                    // of each camera ray
    Wave camera, secondary, bounce, next_secondary, next_bounce;
    std::vector<std::uint8_t> bundle_homogeneous;  // per ray of the wave being shaded
    std::vector<ShadePoint> points;
    std::vector<GlossyPoint> glossy_points;
    OcclusionBatch shadows;
    std::vector<std::uint32_t> shadow_pixel;
    std::vector<Vec3f> shadow_radiance;  // what each shadow ray adds if unblocked
    OcclusionBatch ao;
    AoRayMaker ao_maker;  // makes the rays of `ao`
    std::vector<std::uint32_t> ao_pass_pixel;  // pixel of each camera hit the AO pass traces rays for
    // Transparent shadows: the blocked rays being followed through alpha surfaces.
    std::vector<std::uint32_t> through_index, next_through_index;
    std::vector<Ray> through_rays;
    std::vector<std::uint8_t> through_coherent;
    std::vector<Hit> through_hits;
};

class Integrator {
public:
    Integrator(const Scene& scene, const ShadingInputs& shading, const Camera& camera, const RenderSettings& settings,
               const RenderPlan& plan, const EmitterTable& emitters);

    // Adds sample `sample_index` of every pixel of `tile` to `accum` (RGBA per pixel,
    // rows bottom-up within the tile) and to the pass sums whose buffers are not empty.
    void add_sample_pass(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum,
                         PassSums& passes, TileScratch& scratch, RayDispatcher& dispatcher, RayCounts& counts) const;

private:
    void make_camera_wave(const TileRect& tile, std::uint32_t sample_index, TileScratch& s) const;
    void shade_wave(const Wave& wave, std::vector<float>& accum, TileScratch& s) const;
    void spawn_secondary(const TileRect& tile, std::uint32_t sample_index, const Wave& wave, TileScratch& s) const;
    bool make_child(const TileRect& tile, std::uint32_t sample_index, const Wave& wave, std::size_t i,
                    std::uint32_t child, Ray& ray, PathVertex& path, std::optional<Material>& scratch) const;
    bool bundle_is_homogeneous(const Wave& wave, std::uint32_t start) const;
    bool bundle_is_rough(const Wave& wave, std::size_t i) const;
    const Material& hit_material(const Hit& hit, std::optional<Material>& scratch) const;
    void light_points(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum, TileScratch& s,
                      RayDispatcher& dispatcher, RayCounts& counts) const;
    void add_seen_lights(const Ray& ray, const Hit& hit, const PathVertex& path, std::vector<float>& accum) const;
    void light_by_emitters(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum,
                           TileScratch& s) const;
    bool spawns_rough_children(const PathVertex& path) const;
    bool spawns_bounce(const PathVertex& path) const;
    Vec3f facing_lights(const SurfaceSpot& spot, const Vec3f& ng, const Vec3f& ns) const;
    Ray shadow_ray(const SurfaceSpot& spot, const Vec3f& position, const Vec3f& origin, const Vec3f& ng, const Vec3f& ns,
                   const Vec3f& to, float tmax) const;
    float glossy_light_weight(const Light& light, const LightSample& sample, const Vec3f& origin,
                              const GlossyPoint& point, const Vec3f& wo, bool seen) const;
    void add_shadow_ray(const Ray& ray, std::uint8_t coherent, const PathVertex& path, const Vec3f& radiance,
                        std::vector<float>& accum, bool casts_shadow, TileScratch& s) const;
    void trace_occlusion(RayType type, OcclusionBatch& batch, TileScratch& s, RayDispatcher& dispatcher,
                         RayCounts& counts) const;
    void make_ao_rays(TileScratch& s) const;
    void occlude_points(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum, TileScratch& s,
                        RayDispatcher& dispatcher, RayCounts& counts, std::vector<float>* ao_pass) const;
    void add_camera_passes(const TileRect& tile, std::uint32_t sample_index, PassSums& passes, TileScratch& s,
                           RayDispatcher& dispatcher, RayCounts& counts) const;
    void add_line_passes(const Wave& wave, std::uint32_t sample_index, PassSums& passes) const;
    bool takes_passes(const Material& m, const PathVertex& path) const;
    void spawn_bounces(const TileRect& tile, std::uint32_t sample_index, TileScratch& s) const;
    std::uint32_t image_pixel(const TileRect& tile, std::uint32_t local) const;

    const Scene& scene_;
    const ShadingInputs& shading_;
    const Camera& camera_;
    const RenderSettings& settings_;
    const RenderPlan& plan_;
    const EmitterTable& emitters_;
};

}  // namespace tandem
