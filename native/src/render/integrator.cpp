#include "integrator.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include "../core/float_bounds.h"
#include "rough_lobes.h"
#include "sampler.h"
#include "scatter.h"
#include "terminator.h"

namespace tandem {
namespace {

// The bundle size of the BVH and BSP bundle kernels (8x8 rays).
constexpr std::uint32_t kBundleRays = 64;

// Coplanarity for coherent secondary bundles, as angles, so the test does not depend on
// the scene's scale: normals within ~0.25 degrees, and every triangle's first vertex
// within a slope of 1/256 of the first triangle's plane. The test only picks the route
// of the reflected bundle (all routes give the same hits), so it may be loose.
constexpr float kCoplanarNormalCos = 0.99999f;
constexpr float kCoplanarSlope = 1.0f / 256.0f;

// Children of a path vertex, for path_child_key.
constexpr std::uint32_t kReflectionChild = 0, kRefractionChild = 1, kBounceChild = 2, kPassThroughChild = 3;
// Not a ray: the key an alpha surface's own scattering draws from (shading_key).
constexpr std::uint32_t kAlphaSurfaceScatter = 4;

// The film coverage a camera-line path carries: its throughput, which is grey there.
float film_weight(const PathVertex& path) { return path.throughput.x; }

// The key of the sample streams of a surface's own scattering (light, AO, GI, microfacet
// normal) and of its reflection and refraction children: the path's, or at an alpha
// surface one drawn from it, because its pass-through child goes on with the path's own
// key. The surface behind then draws exactly what it would without the alpha surface in
// front (alpha 0 is invisible bit for bit), and independently of the one in front.
std::uint32_t shading_key(const Material& m, const PathVertex& path) {
    return m.is_transparent() ? path_child_key(path.key, kAlphaSurfaceScatter) : path.key;
}

// Whether a path goes on through material m's transparent part (1 - alpha): not past
// kMaxTransparentBounces alpha surfaces.
bool passes_through(const Material& m, const PathVertex& path) {
    return m.is_transparent() && path.transparent_depth < kMaxTransparentBounces;
}

// A ray continued past a hit at distance t: the same ray with its interval starting just
// after t (what Cycles does for transparent bounces). The hit triangle, and any other at
// exactly t, computes the same t again and is skipped; no origin offset, so nothing depends
// on the scene's scale, and the camera's clip end still holds.
Ray continued_past(const Ray& ray, float t) { return {ray.origin, ray.dir, std::nextafter(t, kInfinity), ray.tmax}; }

// Pixels of a w x h tile in bundle order: 8x8 blocks row by row, the 2x2 packets of a
// block in Morton order, pixels inside a packet row by row (as tools/rays.py emits the
// benchmark's rays). So 4, 16 and 64 consecutive rays are 2x2, 4x4 and 8x8 pixel blocks: the 4x4
// blocks are AVX-512's 16-ray packets, which trace faster than 8x2 strips (measured:
// primary rays 1.1-1.3x), and an 8x8 bundle holds the same rays as before.
void bundle_order(std::uint32_t w, std::uint32_t h, std::vector<std::uint32_t>& order) {
    constexpr std::uint32_t kBlock = 8, kPacket = 2, kSide = kBlock / kPacket;
    static_assert(kSide == 4, "the Morton ranks below interleave 2 bits per axis");
    order.clear();
    for (std::uint32_t by = 0; by < h; by += kBlock) {
        for (std::uint32_t bx = 0; bx < w; bx += kBlock) {
            for (std::uint32_t rank = 0; rank < kSide * kSide; ++rank) {
                // x from the rank's even bits, y from its odd bits.
                const std::uint32_t px = bx + kPacket * ((rank & 1u) | ((rank >> 1) & 2u));
                const std::uint32_t py = by + kPacket * (((rank >> 1) & 1u) | ((rank >> 2) & 2u));
                for (std::uint32_t y = py; y < std::min(py + kPacket, h); ++y) {
                    for (std::uint32_t x = px; x < std::min(px + kPacket, w); ++x) order.push_back(y * w + x);
                }
            }
        }
    }
}

// The balance heuristic: the weight of a sample of density `own` against one of density
// `other` drawn by the other strategy for the same direction.
float balance_weight(float own, float other) { return own / (own + other); }

// The same for a light sample of density 1 / inverse_density (what the emitter table gives)
// against a BSDF sample of density bsdf_pdf.
float light_weight(float inverse_density, float bsdf_pdf) { return 1.0f / (1.0f + bsdf_pdf * inverse_density); }

void add_rgb(std::vector<float>& accum, std::uint32_t pixel, const Vec3f& c) {
    float* out = &accum[4 * static_cast<std::size_t>(pixel)];
    out[0] += c.x;
    out[1] += c.y;
    out[2] += c.z;
}

}  // namespace

void Wave::clear(RayType wave_type) {
    type = wave_type;
    rays.clear();
    paths.clear();
    coherent.clear();
    bundle_starts.clear();
    hits.clear();
}

Integrator::Integrator(const Scene& scene, const ShadingInputs& shading, const Camera& camera,
                       const RenderSettings& settings, const RenderPlan& plan, const EmitterTable& emitters)
    : scene_(scene), shading_(shading), camera_(camera), settings_(settings), plan_(plan), emitters_(emitters) {}

std::uint32_t Integrator::image_pixel(const TileRect& tile, std::uint32_t local) const {
    return (tile.y + local / tile.w) * settings_.width + tile.x + local % tile.w;
}

void Integrator::make_camera_wave(const TileRect& tile, std::uint32_t sample_index, TileScratch& s) const {
    const std::size_t pixels = static_cast<std::size_t>(tile.w) * tile.h;
    if (s.order_rect.w != tile.w || s.order_rect.h != tile.h || s.ray_pixel.size() != pixels) {
        bundle_order(tile.w, tile.h, s.ray_pixel);
        s.order_rect = tile;
    }
    Wave& wave = s.camera;
    wave.clear(RayType::Primary);
    // The pixels' jitters, drawn together (SampleBatch).
    s.jitter.resize(pixels);
    constexpr std::uint32_t kJitterStream = stream_key(0, SampleUse::PixelJitter);
    for (std::size_t k = 0; k < pixels; ++k) {
        const std::uint32_t local = s.ray_pixel[k];
        const SampleStream jitter(settings_.seed, image_pixel(tile, local), kJitterStream);
        s.jitter.set(k, jitter.replica(sample_index), SampleStream::point_index(sample_index, 0, 1));
    }
    s.jitter.draw();
    PathVertex camera_path;
    camera_path.throughput = Vec3f(1.0f);
    camera_path.camera_line = 1;
    camera_path.passes_pending = 1;
    camera_path.lights_seen = LightsSeen::Camera;
    // Written in place: a ray and a path made on the stack and pushed were copied with
    // loads wider than the stores that made them, which stall (a fifth of this function).
    wave.rays.resize(pixels);
    wave.paths.assign(pixels, camera_path);
    // Camera rays come in bundles: all coherent, and each full 64-ray block is an 8x8
    // bundle whose reflections may stay one.
    wave.coherent.assign(pixels, 1);
    for (std::size_t k = 0; k < pixels; ++k) {
        const std::uint32_t local = s.ray_pixel[k];
        const std::uint32_t px = tile.x + local % tile.w;
        const std::uint32_t py = tile.y + local / tile.w;
        const float jx = s.jitter.u1()[k], jy = s.jitter.u2()[k];
        wave.rays[k] = camera_.generate((static_cast<float>(px) + jx) / static_cast<float>(settings_.width),
                                        (static_cast<float>(py) + jy) / static_cast<float>(settings_.height));
        wave.paths[k].pixel = local;
    }
    for (std::uint32_t start = 0; start + kBundleRays <= pixels; start += kBundleRays) wave.bundle_starts.push_back(start);
}

void Integrator::add_sample_pass(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum,
                                 PassSums& passes, TileScratch& s, RayDispatcher& dispatcher, RayCounts& counts) const {
    make_camera_wave(tile, sample_index, s);
    s.camera.hits.resize(s.camera.size());
    dispatcher.intersect(RayType::Primary, s.camera.rays, s.camera.coherent, s.camera.hits, counts);
    add_camera_passes(tile, sample_index, passes, s, dispatcher, counts);

    // Level 0 is the camera wave; level n > 0 holds the secondary and GI rays of level n - 1.
    std::array<const Wave*, 2> level = {&s.camera, nullptr};
    for (;;) {
        s.points.clear();
        s.glossy_points.clear();
        s.next_secondary.clear(RayType::Secondary);
        s.next_bounce.clear(RayType::DiffuseBounce);
        for (const Wave* wave : level) {
            if (!wave) continue;
            shade_wave(*wave, accum, s);
            spawn_secondary(tile, sample_index, *wave, s);
        }
        light_points(tile, sample_index, accum, s, dispatcher, counts);
        // At level 0 the points are the camera's diffuse hits: their shading AO rays serve the AO pass too.
        const bool camera_level = level[0] == &s.camera;
        occlude_points(tile, sample_index, accum, s, dispatcher, counts,
                       camera_level && !passes.ao.empty() ? &passes.ao : nullptr);
        spawn_bounces(tile, sample_index, s);
        if (s.next_secondary.size() == 0 && s.next_bounce.size() == 0) break;
        std::swap(s.secondary, s.next_secondary);
        std::swap(s.bounce, s.next_bounce);
        for (Wave* wave : {&s.secondary, &s.bounce}) {
            wave->hits.resize(wave->size());
            dispatcher.intersect(wave->type, wave->rays, wave->coherent, wave->hits, counts);
        }
        // Camera rays continued through alpha surfaces are secondary rays.
        if (plan_.pass_through) add_line_passes(s.secondary, sample_index, passes);
        level = {&s.secondary, &s.bounce};
    }
}

// The depth (first sample) and shading normal passes of a wave's camera-line paths that
// still wait for them: from the first surface along the camera's line of sight whose alpha
// reaches the pass alpha threshold (Cycles' View Layer Alpha Threshold, default 0.5), or
// past which the path may go no further; a line that finds none leaves the sky's values.
void Integrator::add_line_passes(const Wave& wave, std::uint32_t sample_index, PassSums& passes) const {
    const bool depth = !passes.depth.empty() && sample_index == 0;
    const bool normal = !passes.normal.empty();
    if (!depth && !normal) return;
    std::optional<Material> scratch;  // the material of a hit with factor textures
    for (std::size_t i = 0; i < wave.size(); ++i) {
        const PathVertex& path = wave.paths[i];
        const Hit& hit = wave.hits[i];
        if (!path.camera_line || !path.passes_pending) continue;
        if (!hit.found()) {
            if (depth) passes.depth[path.pixel] = kBackgroundDepth;
            continue;
        }
        const auto prim = static_cast<std::uint32_t>(hit.prim);
        const Material& m = hit_material(hit, scratch);
        if (!takes_passes(m, path)) continue;
        const Ray& ray = wave.rays[i];
        if (depth) passes.depth[path.pixel] = hit.t * dot(ray.dir, -camera_.back);
        if (!normal) continue;
        Vec3f n = normalize(scene_.geometric_normal(prim));
        const bool from_back = dot(n, ray.dir) > 0.0f;
        if (from_back) n = -n;  // the side the camera sees
        const Vec3f ns = shading_.surface_normal(m, prim, hit.u, hit.v, n, from_back);
        float* out = &passes.normal[3 * static_cast<std::size_t>(path.pixel)];
        out[0] += ns.x;
        out[1] += ns.y;
        out[2] += ns.z;
    }
}

// Whether a camera-line path writes the depth and normal passes at material m.
bool Integrator::takes_passes(const Material& m, const PathVertex& path) const {
    const float threshold = settings_.passes.alpha_threshold;
    return !passes_through(m, path) || threshold == 0.0f || m.alpha >= threshold;
}

// The passes besides Combined from the camera wave just traced: depth and normal
// (add_line_passes) and the ambient occlusion of each camera ray's hit. The AO pass reuses
// the shading's AO rays of diffuse hits (occlude_points) and traces kAoPassRays of its own
// from every other hit, from the camera vertex's AO stream, which the shading leaves
// unused there; they only feed the pass, so Combined is the same with the pass on or off.
void Integrator::add_camera_passes(const TileRect& tile, std::uint32_t sample_index, PassSums& passes,
                                   TileScratch& s, RayDispatcher& dispatcher, RayCounts& counts) const {
    const Wave& wave = s.camera;
    add_line_passes(wave, sample_index, passes);
    if (passes.ao.empty()) return;
    s.ao_maker.clear();
    s.ao_pass_pixel.clear();
    std::optional<Material> scratch;  // the material of a hit with factor textures
    for (std::size_t i = 0; i < wave.size(); ++i) {
        const std::uint32_t pixel = wave.paths[i].pixel;
        const Hit& hit = wave.hits[i];
        // The sky adds 0 to the AO pass, as Cycles writes it (film_write_ambient_occlusion
        // runs only at surface hits).
        if (!hit.found()) continue;
        const auto prim = static_cast<std::uint32_t>(hit.prim);
        const Material& m = hit_material(hit, scratch);
        if (plan_.shading_ao && m.is_diffuse()) continue;
        Vec3f n = normalize(scene_.geometric_normal(prim));
        const bool from_back = dot(n, wave.rays[i].dir) > 0.0f;
        if (from_back) n = -n;  // the side the camera sees
        const Vec3f ns = shading_.surface_normal(m, prim, hit.u, hit.v, n, from_back);
        const Vec3f origin = offset_ray_origin(scene_.surface_point(prim, hit.u, hit.v), n);
        const SampleStream stream(settings_.seed, image_pixel(tile, pixel),
                                  stream_key(shading_key(m, wave.paths[i]), SampleUse::AmbientOcclusion));
        s.ao_maker.add(stream, sample_index, kAoPassRays, origin, ns, n, OcclusionBatch::crossings_left(wave.paths[i]));
        s.ao_pass_pixel.push_back(pixel);
    }
    if (s.ao_maker.size() == 0) return;
    make_ao_rays(s);
    trace_occlusion(RayType::AmbientOcclusion, s.ao, s, dispatcher, counts);
    constexpr float kPerRay = 1.0f / static_cast<float>(kAoPassRays);
    for (std::size_t k = 0; k < s.ao_pass_pixel.size(); ++k) {
        float open = 0.0f;  // a sum of 0s and 1s, exact, unless alpha surfaces let rays partly through
        for (std::uint32_t j = 0; j < kAoPassRays; ++j) open += s.ao.through[k * kAoPassRays + j];
        passes.ao[s.ao_pass_pixel[k]] += open * kPerRay;
    }
}

// Background, emission, film coverage, and the diffuse and rough points of a traced wave.
void Integrator::shade_wave(const Wave& wave, std::vector<float>& accum, TileScratch& s) const {
    // With AO on, AO rays stand for the world's light on diffuse surfaces, so a GI ray
    // that escapes adds nothing (it would count that light twice).
    const bool bounce_sees_world = !(wave.type == RayType::DiffuseBounce && plan_.shading_ao);
    const bool transparent_film = settings_.transparent_background;
    std::optional<Material> scratch;  // the material of a hit with factor textures
    for (std::size_t i = 0; i < wave.size(); ++i) {
        const PathVertex& path = wave.paths[i];
        float* pixel_alpha = &accum[4 * static_cast<std::size_t>(path.pixel) + 3];
        const Hit& hit = wave.hits[i];
        if (plan_.lights_seen && path.lights_seen != LightsSeen::None) {
            add_seen_lights(wave.rays[i], hit, path, accum);
        }
        if (!hit.found()) {
            // A transparent film leaves out the sky the camera sees (through alpha
            // surfaces too), as Cycles does: no colour, no coverage.
            const bool film_sky = path.camera_line && transparent_film;
            if (bounce_sees_world && !film_sky) add_rgb(accum, path.pixel, path.throughput * shading_.world_color);
            if (path.camera_line && !transparent_film) *pixel_alpha += film_weight(path);
            continue;
        }
        const auto prim = static_cast<std::uint32_t>(hit.prim);
        const Material& m = hit_material(hit, scratch);
        if (path.camera_line) {
            // The surface covers the film by its alpha; where the path may not pass
            // through any more, what lies beyond is lost and the surface covers it all.
            *pixel_alpha += passes_through(m, path) ? film_weight(path) * m.alpha : film_weight(path);
        }
        if (m.is_emissive()) {
            // An emitter the ray's vertex also sampled as a light: weighted against that sample.
            float weight = 1.0f;
            if (path.bsdf_pdf > 0.0f && m.is_sampled_emitter()) {
                const float light_pdf = emitters_.density(scene_, prim, wave.rays[i], hit.t);
                if (light_pdf > 0.0f) weight = balance_weight(path.bsdf_pdf, light_pdf);
            }
            if (weight > 0.0f) add_rgb(accum, path.pixel, path.throughput * (m.emitted() * weight));
        }
        const bool diffuse = m.is_diffuse(), rough = m.is_rough();
        if (!diffuse && !rough) continue;
        const Vec3f d = wave.rays[i].dir;
        Vec3f n = normalize(scene_.geometric_normal(prim));
        const bool from_back = dot(n, d) > 0.0f;
        if (from_back) n = -n;  // the side the ray arrives from
        const Vec3f ns = shading_.surface_normal(m, prim, hit.u, hit.v, n, from_back);
        const Vec3f smooth = m.perturbs_normal() ? shading_.shading_normal(prim, hit.u, hit.v, n) : ns;
        const Vec3f p = scene_.surface_point(prim, hit.u, hit.v);
        const Vec3f base = shading_.base_color(m, prim, hit.u, hit.v);
        RoughLobes lobes;
        if (rough) lobes = RoughLobes::at(m, base, normalize(d), n, ns, !from_back);
        if (diffuse) {
            // Made in place: a point built on the stack and copied in was read back in 16-byte
            // pieces over its fields' smaller stores, which the CPU cannot forward (the
            // walkthrough's shading 4 % slower).
            ShadePoint& point = s.points.emplace_back();
            point.position = p;
            point.spot = {prim, hit.u, hit.v};
            point.origin = offset_ray_origin(p, n);
            point.normal = n;
            point.shading_normal = ns;
            point.smooth_normal = smooth;
            point.soften_bumps = m.bump_map_correction;
            point.weight = path.throughput * base * m.diffuse_weight();
            if (m.has_specular_layer()) {
                // Darkened by what its specular layer reflects, seen along the ray, to the
                // normal the layer's lobe takes (RoughLobes::at), with the lobe's
                // multiscatter compensation where it has one (only rough lobes do).
                const Vec3f wi = -normalize(d);
                const Vec3f layer_normal = rough ? lobes.n : m.specular_lobe_normal(n, wi, ns);
                const Vec3f* scale = m.is_multiscatter_specular_layer() ? &lobes.layer_scale : nullptr;
                point.weight = point.weight * m.specular_layer().base_weight(m.roughness, dot(layer_normal, wi), scale);
            }
            point.path = path;
            point.path.key = shading_key(m, path);
            point.coherent = wave.coherent[i];
        }
        if (rough) {
            GlossyPoint& point = s.glossy_points.emplace_back();
            point.position = p;
            point.spot = {prim, hit.u, hit.v};
            point.shading_normal = smooth;
            point.lobes = lobes;
            point.path = path;
            point.path.key = shading_key(m, path);
            point.coherent = wave.coherent[i];
            // A diffuse point just made here samples each light from the same origin and
            // normals (and the same stream), so its shadow rays are the ones the lobes'
            // reflection side would trace: one ray lights both (the lobes may take the
            // geometric normal instead where the view lies below the shading normal).
            if (diffuse && point.lobes.n == ns) {
                s.points.back().glossy = static_cast<std::int32_t>(s.glossy_points.size() - 1);
                point.lit_with_diffuse = 1;
            }
        }
    }
}

// Whether the 64 rays from `start` all hit one homogeneous surface: coplanar triangles
// of one material (the paper's Fig. 7), so their mirror images form one coherent bundle.
bool Integrator::bundle_is_homogeneous(const Wave& wave, std::uint32_t start) const {
    const Hit& first = wave.hits[start];
    if (!first.found()) return false;
    const auto prim0 = static_cast<std::uint32_t>(first.prim);
    const std::uint32_t material = shading_.triangle_material[prim0];
    const Vec3f n0 = normalize(scene_.geometric_normal(prim0));
    const Vec3f p0 = scene_.surface_point(prim0, 0.0f, 0.0f);
    for (std::uint32_t i = start + 1; i < start + kBundleRays; ++i) {
        const Hit& hit = wave.hits[i];
        if (!hit.found()) return false;
        const auto prim = static_cast<std::uint32_t>(hit.prim);
        if (prim == prim0) continue;
        if (shading_.triangle_material[prim] != material) return false;
        const Vec3f n = normalize(scene_.geometric_normal(prim));
        if (!(std::fabs(dot(n, n0)) >= kCoplanarNormalCos)) return false;
        const Vec3f d = scene_.surface_point(prim, 0.0f, 0.0f) - p0;
        if (!(std::fabs(dot(d, n0)) <= kCoplanarSlope * length(d))) return false;
    }
    return true;
}

// The secondary children of a wave's hits: reflection, refraction (ideal, or sampled
// about a GGX normal on rough metal and glass) and pass-through (alpha), first every
// reflection child, then every refraction child, then every pass-through child, each in
// the wave's order. The ideal and pass-through children of a homogeneous coherent bundle
// are then 64 consecutive rays: a coherent bundle again. Rough children scatter, so they
// never are. Pass-through children of GI rays stay GI rays (with AO on, one that escapes
// must add nothing, like its parent).
void Integrator::spawn_secondary(const TileRect& tile, std::uint32_t sample_index, const Wave& wave,
                                 TileScratch& s) const {
    if (!plan_.has(RayType::Secondary)) return;
    s.bundle_homogeneous.assign(wave.size(), 0);
    for (const std::uint32_t start : wave.bundle_starts) {
        if (bundle_is_homogeneous(wave, start)) {
            std::fill_n(s.bundle_homogeneous.begin() + start, kBundleRays, std::uint8_t{1});
        }
    }
    // The material of a hit with factor textures, made once here rather than per call: an
    // optional Material made per child was zero-filled each time (128 bytes, 10 % of the
    // walkthrough's shading time).
    std::optional<Material> scratch;
    for (const std::uint32_t child : {kReflectionChild, kRefractionChild, kPassThroughChild}) {
        const bool pass_through = child == kPassThroughChild;
        if (pass_through && !plan_.pass_through) continue;  // no alpha material: no pass over the hits
        Wave& next = pass_through && wave.type == RayType::DiffuseBounce ? s.next_bounce : s.next_secondary;
        std::size_t bundle = 0;        // next entry of wave.bundle_starts
        std::size_t bundle_first = 0;  // first child made by the current bundle's rays
        for (std::size_t i = 0; i < wave.size(); ++i) {
            const bool starts_bundle = bundle < wave.bundle_starts.size() && wave.bundle_starts[bundle] == i;
            if (starts_bundle) bundle_first = next.size();
            // Made in place, and dropped if there is none: a child made on the stack and
            // pushed was read back in pieces wider than the stores that made it, which stall.
            Ray& ray = next.rays.emplace_back();
            PathVertex& path = next.paths.emplace_back();
            if (wave.hits[i].found() && make_child(tile, sample_index, wave, i, child, ray, path, scratch)) {
                next.coherent.push_back(0);
            } else {
                next.rays.pop_back();
                next.paths.pop_back();
            }
            const bool ends_bundle = bundle < wave.bundle_starts.size() && wave.bundle_starts[bundle] + kBundleRays - 1 == i;
            if (ends_bundle) {
                const bool stays_bundle = s.bundle_homogeneous[i] && (pass_through || !bundle_is_rough(wave, i)) &&
                                          next.size() - bundle_first == kBundleRays;
                if (stays_bundle) {
                    std::fill_n(next.coherent.begin() + static_cast<std::ptrdiff_t>(bundle_first), kBundleRays,
                                std::uint8_t{1});
                    next.bundle_starts.push_back(static_cast<std::uint32_t>(bundle_first));
                }
                ++bundle;
            }
        }
    }
}

// Whether the homogeneous bundle that ray i belongs to hit a rough material (one
// material, so any of its rays tells). With factor textures its rays may see different
// values: the bundle counts as rough if any value the textures give makes the material
// rough, and its children are then traced as incoherent rays (which find the same hits).
bool Integrator::bundle_is_rough(const Wave& wave, std::size_t i) const {
    const auto prim = static_cast<std::uint32_t>(wave.hits[i].prim);
    return shading_.holds_somewhere(shading_.materials[shading_.triangle_material[prim]],
                                    [](const Material& m) { return m.is_rough(); });
}

// The material of a hit: its triangle's, or, where that has factor textures, the values
// they give at the hit (ShadingInputs::material_at), written to `scratch`.
const Material& Integrator::hit_material(const Hit& hit, std::optional<Material>& scratch) const {
    const auto prim = static_cast<std::uint32_t>(hit.prim);
    const Material& m = shading_.materials[shading_.triangle_material[prim]];
    if (!m.has_factor_textures()) return m;
    return scratch.emplace(shading_.material_at(m, prim, hit.u, hit.v));
}

// Child `child` of ray i of the wave (which hit something), if its material and the
// path's depths make one.
bool Integrator::make_child(const TileRect& tile, std::uint32_t sample_index, const Wave& wave, std::size_t i,
                            std::uint32_t child, Ray& ray, PathVertex& c, std::optional<Material>& scratch) const {
    const PathVertex& path = wave.paths[i];
    const Hit& hit = wave.hits[i];
    const auto prim = static_cast<std::uint32_t>(hit.prim);
    const Material& m = hit_material(hit, scratch);
    if (child == kPassThroughChild) {
        // Straight on with the transparent part, 1 - alpha.
        if (!passes_through(m, path)) return false;
        c = path;  // the same path, going on: the same key
        c.throughput = path.throughput * m.transparency();
        c.transparent_depth = static_cast<std::uint8_t>(path.transparent_depth + 1);
        c.passes_pending = path.passes_pending && !takes_passes(m, path);
        ray = continued_past(wave.rays[i], hit.t);
        return max_component(c.throughput) > 0.0f;
    }
    if (!m.is_specular() || path.specular_depth >= settings_.max_depth) return false;
    if (child == kRefractionChild && !(m.glass_weight() > 0.0f)) return false;  // only glass refracts
    c = path;
    c.key = path_child_key(shading_key(m, path), child);
    c.camera_line = 0;
    c.specular_depth = static_cast<std::uint8_t>(path.specular_depth + 1);
    const Vec3f d = normalize(wave.rays[i].dir);
    const Vec3f ng_outward = normalize(scene_.geometric_normal(prim));
    const bool entering = dot(d, ng_outward) < 0.0f;
    const Vec3f ng = entering ? ng_outward : -ng_outward;  // faces the ray
    const Vec3f ns_interpolated = shading_.surface_normal(m, prim, hit.u, hit.v, ng, !entering);
    const Vec3f p = scene_.surface_point(prim, hit.u, hit.v);
    const Vec3f tint = shading_.base_color(m, prim, hit.u, hit.v);
    if (m.is_rough()) {
        // One GGX normal per hit, from the vertex's own stream, for both children.
        const RoughLobes lobes = RoughLobes::at(m, tint, d, ng, ns_interpolated, entering);
        const SampleStream stream(settings_.seed, image_pixel(tile, path.pixel),
                                  stream_key(shading_key(m, path), SampleUse::MicrofacetNormal));
        float u1, u2;
        stream.sample(sample_index, u1, u2);
        const Vec3f h = lobes.sample_normal(u1, u2);
        Vec3f dir, weight;
        const bool made = child == kReflectionChild ? lobes.reflect_about(h, dir, weight) : lobes.refract_about(h, dir, weight);
        if (!made) return false;
        c.throughput = path.throughput * weight;
        if (child == kRefractionChild && lobes.refracts_straight()) {
            // A delta, which light sampling never meets: it sees emitters and lights as an ideal refraction.
            c.bsdf_pdf = 0.0f;
            c.lights_seen = LightsSeen::Transmission;
        } else {
            // The glossy point drew emitter and light samples, against which what it sees is weighted.
            c.bsdf_pdf = lobes.pdf(dir);
            c.lights_seen = child == kReflectionChild ? LightsSeen::SampledGlossy : LightsSeen::SampledTransmission;
        }
        ray = {offset_ray_origin(p, child == kReflectionChild ? ng : -ng), dir, 0.0f, kInfinity};
        return max_component(c.throughput) > 0.0f;
    }
    c.bsdf_pdf = 0.0f;  // an ideal reflection or refraction: its vertex samples no emitter or light
    c.lights_seen = child == kReflectionChild ? LightsSeen::Glossy : LightsSeen::Transmission;
    // Ideal lobes are specular lobes: they take the material's specular normal.
    const Vec3f ns = m.specular_normal(ng, -d, ns_interpolated);
    const float eta = entering ? 1.0f / m.ior : m.ior;
    const float cos_i = std::clamp(-dot(d, ns), 0.0f, 1.0f);
    const float fresnel = m.glass_weight() > 0.0f ? fresnel_dielectric(cos_i, eta) : 0.0f;
    if (child == kReflectionChild) {
        // Metal reflects with Schlick's Fresnel from F0 = its base colour (as rough metal
        // and Cycles do), glass reflects white with the dielectric Fresnel weight, and the
        // specular layer with its own Fresnel factor.
        const Vec3f metal = schlick_fresnel(vmax(vmin(tint, Vec3f(1.0f)), Vec3f(0.0f)), cos_i);
        Vec3f reflectance = metal * m.metal_weight() + Vec3f(m.glass_weight() * fresnel);
        const SpecularLayer& layer = m.specular_layer();
        if (layer.present()) {
            // At the cosine to the normal the layer's darkening of the base took (shade_wave).
            const Vec3f layer_normal = dot(ns, d) < 0.0f ? ns : ng;
            reflectance += layer.fresnel(std::clamp(-dot(d, layer_normal), 0.0f, 1.0f)) * layer.weight;
        }
        c.throughput = path.throughput * reflectance;
        Vec3f r = reflect(d, ns);
        if (!(dot(r, ng) > 0.0f)) r = reflect(d, ng);  // shading normal bent it into the surface
        ray = {offset_ray_origin(p, ng), r, 0.0f, kInfinity};
        return max_component(c.throughput) > 0.0f;
    }
    Vec3f t;
    bool refracted = refract(d, ns, eta, t) && dot(t, ng) < 0.0f;
    if (!refracted) refracted = refract(d, ng, eta, t);
    c.throughput = path.throughput * glass_crossing_tint(tint) * (m.glass_weight() * (1.0f - fresnel));
    ray = {offset_ray_origin(p, -ng), t, 0.0f, kInfinity};
    return refracted && max_component(c.throughput) > 0.0f;
}

// Direct light from the lights at every diffuse and rough point: one sample and, for a
// light that casts shadows, one shadow ray per point and light (at a rough glass point, one
// per side of the surface that the sample lies on). Lights in the outer loop, so the shadow
// rays of one light from one bundle's points stay together. A soft light (with a size)
// samples a point on it from its own stream of the path vertex, so the image stays
// independent of tiles, threads and strategy. Rays sampled off rough surfaces never see
// these lights (they are not geometry), so this is their only light: no double counting.
void Integrator::light_points(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum,
                              TileScratch& s, RayDispatcher& dispatcher, RayCounts& counts) const {
    s.shadows.clear();
    s.shadow_pixel.clear();
    s.shadow_radiance.clear();
    constexpr float kInvPi = std::numbers::inv_pi_v<float>;
    for (std::size_t l = 0; l < shading_.lights.size(); ++l) {
        const Light& light = shading_.lights[l];
        const bool soft = light.is_soft();
        auto sample_point = [&](const PathVertex& path, float& u1, float& u2) {
            u1 = u2 = 0.5f;
            if (!soft) return;
            const SampleStream stream(settings_.seed, image_pixel(tile, path.pixel),
                                      light_stream_key(path.key, static_cast<std::uint32_t>(l)));
            stream.sample(sample_index, u1, u2);
        };
        // Cycles' ray visibility: Glossy gates metal and the specular layer, and glass (one
        // lobe that reflects and refracts) is lit unless both Glossy and Transmission are off.
        const bool opaque_lobes = light.lights_glossy;
        const bool glass_lobe = light.lights_glossy || light.lights_transmission;
        for (const ShadePoint& point : s.points) {
            // It traces its hit's rough reflection's ray too, which the light may light alone.
            const bool glossy_part =
                point.glossy >= 0 &&
                (opaque_lobes ||
                 (glass_lobe && s.glossy_points[static_cast<std::size_t>(point.glossy)].lobes.glass > 0.0f));
            if (!light.lights_diffuse && !glossy_part) continue;
            float u1, u2;
            sample_point(point.path, u1, u2);
            LightSample sample;
            const Vec3f facing = facing_lights(point.spot, point.normal, point.smooth_normal);
            if (!sample_light(light, point.origin, point.shading_normal, facing, u1, u2, sample)) continue;
            Vec3f radiance(0.0f);
            if (light.lights_diffuse) {
                radiance = point.weight * light.emission * (kInvPi * sample.scale * point.bump_shadowing(sample.to_light));
            }
            if (glossy_part) {
                // sample.scale carries the cosine: radiance = throughput * f * emission * scale.
                const GlossyPoint& glossy = s.glossy_points[static_cast<std::size_t>(point.glossy)];
                const Vec3f wo = normalize(sample.to_light);
                const Vec3f f = glossy.lit_from(wo) ? glossy.lobes.eval(wo, opaque_lobes, glass_lobe) : Vec3f(0.0f);
                if (max_component(f) > 0.0f) {
                    const float weight = glossy_light_weight(light, sample, point.origin, glossy, wo, light.lights_glossy);
                    radiance += glossy.path.throughput * f * light.emission * (sample.scale * weight);
                }
            }
            if (!light.lights_diffuse && !(max_component(radiance) > 0.0f)) continue;
            const Ray ray = shadow_ray(point.spot, point.position, point.origin, point.normal, point.smooth_normal,
                                       sample.to_light, sample.tmax);
            add_shadow_ray(ray, point.coherent, point.path, radiance, accum, light.cast_shadow, s);
        }
        for (const GlossyPoint& point : s.glossy_points) {
            float u1, u2;
            sample_point(point.path, u1, u2);
            const RoughLobes& lobes = point.lobes;
            // The side the ray came from (reflection) and, for glass, the far side (refraction).
            const int sides = lobes.glass > 0.0f ? 2 : 1;
            for (int side = point.lit_with_diffuse ? 1 : 0; side < sides; ++side) {
                if (!(side == 0 ? opaque_lobes || (glass_lobe && lobes.glass > 0.0f) : glass_lobe)) continue;
                const Vec3f ns = side == 0 ? lobes.n : -lobes.n;
                const Vec3f ng = side == 0 ? lobes.ng : -lobes.ng;
                const Vec3f origin = offset_ray_origin(point.position, ng);
                LightSample sample;
                const Vec3f facing = side == 0 ? facing_lights(point.spot, ng, ns) : ng;
                if (!sample_light(light, origin, ns, facing, u1, u2, sample)) continue;
                // sample.scale carries the cosine: radiance = throughput * f * emission * scale.
                const Vec3f wo = normalize(sample.to_light);
                if (!point.lit_from(wo)) continue;
                const Vec3f f = lobes.eval(wo, opaque_lobes, glass_lobe);
                if (!(max_component(f) > 0.0f)) continue;
                // Weighted against the child on this side, where it sees the light.
                const bool seen = side == 0 ? light.lights_glossy : light.lights_transmission;
                const float weight = glossy_light_weight(light, sample, origin, point, wo, seen);
                const Vec3f radiance = point.path.throughput * f * light.emission * (sample.scale * weight);
                const Vec3f interpolated = side == 0 ? point.shading_normal : -point.shading_normal;
                const Ray ray = shadow_ray(point.spot, point.position, origin, ng, interpolated, sample.to_light,
                                           sample.tmax);
                add_shadow_ray(ray, point.coherent, point.path, radiance, accum, light.cast_shadow, s);
            }
        }
    }
    light_by_emitters(tile, sample_index, accum, s);
    if (s.shadows.size() == 0) return;
    trace_occlusion(RayType::Shadow, s.shadows, s, dispatcher, counts);
    for (std::size_t r = 0; r < s.shadows.size(); ++r) {
        const float through = s.shadows.through[r];
        if (through > 0.0f) add_rgb(accum, s.shadow_pixel[r], s.shadow_radiance[r] * through);
    }
}

// The lights whose shapes a ray sees before what it hits (light_seen), by the kind of ray
// (LightsSeen), weighted against its vertex's light samples where it is a rough point's.
void Integrator::add_seen_lights(const Ray& ray, const Hit& hit, const PathVertex& path, std::vector<float>& accum) const {
    const bool sampled = path.lights_seen == LightsSeen::SampledGlossy || path.lights_seen == LightsSeen::SampledTransmission;
    // A rough ray sees a light where its vertex's shadow ray to it would get through: that
    // ray stops at kShadowRayEnd of the way (so a light flush with a surface lights past
    // it), so this one sees lights up to its hit / kShadowRayEnd, and a continuation past
    // an alpha surface those from its start / kShadowRayEnd on: each light in one segment.
    Ray seen_ray = ray;
    float t_end = hit.found() ? hit.t : ray.tmax;
    if (sampled) {
        seen_ray.tmin = ray.tmin / kShadowRayEnd;
        if (hit.found()) t_end = hit.t / kShadowRayEnd;
    }
    const float length_dir = length(ray.dir);
    for (const Light& light : shading_.lights) {
        bool sees = false;
        switch (path.lights_seen) {
            case LightsSeen::None: break;
            case LightsSeen::Camera: sees = light.seen_by_camera; break;
            case LightsSeen::Glossy: sees = light.lights_glossy; break;
            case LightsSeen::Transmission: sees = light.lights_transmission; break;
            case LightsSeen::SampledGlossy: sees = light.weighs_rough_rays() && light.lights_glossy; break;
            case LightsSeen::SampledTransmission: sees = light.weighs_rough_rays() && light.lights_transmission; break;
        }
        Vec3f radiance;
        float t_seen = 0.0f;
        if (!sees || !light_seen(light, seen_ray, t_end, !hit.found(), radiance, &t_seen)) continue;
        float weight = 1.0f;
        if (sampled) {
            // Where light sampling draws no density (a sphere from inside), it alone counts the light.
            const float light_density = light_pdf(light, ray.origin, ray.dir / length_dir, t_seen * length_dir);
            if (!(light_density > 0.0f)) continue;
            weight = balance_weight(path.bsdf_pdf, light_density);
        }
        add_rgb(accum, path.pixel, path.throughput * (radiance * weight));
    }
}

// The emitters' light at every diffuse and rough point (emitters.h): one point on them per
// shading point, drawn from the vertex's own streams, and one shadow ray to it. A diffuse
// point lights the rough lobes of its hit with it too (ShadePoint::glossy) where the point
// lies above the surface; a rough point lights the side the point lies on, unless that is
// the side its diffuse point lit. Each lobe's part is weighted against the ray that lobe
// samples (multiple importance sampling, the balance heuristic; PathVertex::bsdf_pdf),
// where the path goes on by one: a GI bounce, a rough reflection or refraction.
void Integrator::light_by_emitters(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum,
                                   TileScratch& s) const {
    if (emitters_.empty()) return;
    constexpr double kPickLow = 1.0 / 16777216.0;  // 2^-24: the second number refines the first
    auto draw = [&](const PathVertex& path, const Vec3f& origin, EmitterSample& sample) {
        const std::uint32_t pixel = image_pixel(tile, path.pixel);
        const SampleStream pick(settings_.seed, pixel, light_stream_key(path.key, kEmitterPickStream));
        const SampleStream point(settings_.seed, pixel, light_stream_key(path.key, kEmitterPointStream));
        float p1, p2, u1, u2;
        pick.sample(sample_index, p1, p2);
        point.sample(sample_index, u1, u2);
        const double at = std::min(static_cast<double>(p1) + static_cast<double>(p2) * kPickLow, 1.0 - kPickLow * kPickLow);
        return emitters_.sample(scene_, origin, at, u1, u2, sample);
    };
    for (const ShadePoint& point : s.points) {
        EmitterSample sample;
        if (!draw(point.path, point.origin, sample)) continue;
        const Vec3f wo = normalize(sample.to_emitter);
        // No light through the surface: below the facet neither this sample nor the point's
        // GI ray, which ends there (spawn_bounces), takes any.
        if (!(dot(point.normal, wo) > 0.0f)) continue;
        // The diffuse part: the BSDF times the cosine, cos / pi, which is also the density of
        // the point's GI ray, so that this sample and the ray estimate the same light and
        // their weights sum to 1.
        const float diffuse = cosine_about_pdf(point.shading_normal, wo);
        const float diffuse_weight = spawns_bounce(point.path) ? light_weight(sample.inverse_density, diffuse) : 1.0f;
        // The normal map's shadowing weighs the value, not the densities the weight compares.
        const float shadowing = point.bump_shadowing(wo);
        Vec3f radiance = point.weight * sample.radiance * (diffuse * shadowing * sample.inverse_density * diffuse_weight);
        if (point.glossy >= 0 && dot(s.glossy_points[static_cast<std::size_t>(point.glossy)].lobes.n, wo) > 0.0f) {
            const GlossyPoint& glossy = s.glossy_points[static_cast<std::size_t>(point.glossy)];
            const Vec3f f = glossy.lit_from(wo) ? glossy.lobes.eval(wo) : Vec3f(0.0f);
            if (max_component(f) > 0.0f) {
                const float weight =
                    spawns_rough_children(glossy.path) ? light_weight(sample.inverse_density, glossy.lobes.pdf(wo))
                                                       : 1.0f;
                radiance += glossy.path.throughput * f * sample.radiance *
                            (dot(glossy.lobes.n, wo) * sample.inverse_density * weight);
            }
        }
        if (!(max_component(radiance) > 0.0f)) continue;
        const Ray ray = shadow_ray(point.spot, point.position, point.origin, point.normal, point.smooth_normal,
                                   sample.to_emitter, kShadowRayEnd);
        add_shadow_ray(ray, point.coherent, point.path, radiance, accum, true, s);
    }
    for (const GlossyPoint& point : s.glossy_points) {
        const RoughLobes& lobes = point.lobes;
        // Lit above by its diffuse point's ray; opaque lobes have nothing below.
        if (point.lit_with_diffuse && !(lobes.glass > 0.0f)) continue;
        // The same draw as its diffuse point's, if it has one (the same streams): offset to
        // the side the emitter point lies on once it is known.
        EmitterSample sample;
        if (!draw(point.path, point.position, sample)) continue;
        const bool above = dot(lobes.ng, sample.to_emitter) > 0.0f;
        if (above && point.lit_with_diffuse) continue;
        const Vec3f origin = offset_ray_origin(point.position, above ? lobes.ng : -lobes.ng);
        const Vec3f to = sample.to_emitter + (point.position - origin);  // to the same emitter point
        const Vec3f wo = normalize(to);
        const Vec3f ns = above ? lobes.n : -lobes.n, ng = above ? lobes.ng : -lobes.ng;
        if (!light_detail::faces(ns, ng, wo) || !point.lit_from(wo)) continue;
        const Vec3f f = lobes.eval(wo);
        if (!(max_component(f) > 0.0f)) continue;
        const float weight =
            spawns_rough_children(point.path) ? light_weight(sample.inverse_density, lobes.pdf(wo)) : 1.0f;
        const Vec3f radiance =
            point.path.throughput * f * sample.radiance * (dot(ns, wo) * sample.inverse_density * weight);
        if (!(max_component(radiance) > 0.0f)) continue;
        const Ray ray = shadow_ray(point.spot, point.position, origin, ng,
                                   above ? point.shading_normal : -point.shading_normal, to, kShadowRayEnd);
        add_shadow_ray(ray, point.coherent, point.path, radiance, accum, true, s);
    }
}

// The normal above which a light must lie to light a point of `spot` (geometric normal
// `ng`, normal of the lobe `ns`, on the side the ray came from): `ng`, or, on a triangle with
// a shadow terminator offset, `ns` (a light just below the facet and above the round surface
// its normals describe reaches the point by a shadow ray from that surface, as in Cycles,
// which tests lights against the shading normal alone).
Vec3f Integrator::facing_lights(const SurfaceSpot& spot, const Vec3f& ng, const Vec3f& ns) const {
    return shading_.terminator_cutoff(spot.prim) > 0.0f ? ns : ng;
}

// A shadow ray from surface point `position` of `spot`, offset to `origin` on the side of
// geometric normal `ng` that it leaves (where the interpolated shading normal is `ns`),
// along `to` (to the light point, reached at t = 1, or
// a direction for a distant light, whose tmax is infinite). Near the shadow terminator of
// a smooth-shaded triangle (terminator.h) it starts from the point lifted toward the round
// surface instead, aimed at the same light point; the light's sample, drawn at `origin`,
// stays as it is, as in Cycles.
Ray Integrator::shadow_ray(const SurfaceSpot& spot, const Vec3f& position, const Vec3f& origin, const Vec3f& ng,
                           const Vec3f& ns, const Vec3f& to, float tmax) const {
    const float cutoff = shading_.terminator_cutoff(spot.prim);
    if (cutoff > 0.0f) {
        const float amount = terminator_lift_amount(cutoff, ns, ng, normalize(to));
        if (amount > 0.0f) {
            const std::size_t first = 3 * static_cast<std::size_t>(spot.prim);
            const auto indices = scene_.indices();
            const auto vertices = scene_.vertices();
            const Vec3f corners[3] = {vertices[indices[first]], vertices[indices[first + 1]],
                                      vertices[indices[first + 2]]};
            const Vec3f normals[3] = {shading_.corner_normals[first], shading_.corner_normals[first + 1],
                                      shading_.corner_normals[first + 2]};
            const Vec3f lift = smooth_surface_lift(corners, normals, spot.u, spot.v, ng);
            if (all_finite(lift)) {  // corner normals given through the API may not be
                const Vec3f start = offset_ray_origin(position + lift * amount, ng);
                return {start, tmax == kInfinity ? to : to + (origin - start), 0.0f, tmax};
            }
        }
    }
    return {origin, to, 0.0f, tmax};
}

// Whether a rough point's path goes on by a sampled reflection or refraction (make_child).
bool Integrator::spawns_rough_children(const PathVertex& path) const {
    return plan_.has(RayType::Secondary) && path.specular_depth < settings_.max_depth;
}

// Whether a diffuse point's path goes on by a GI bounce (spawn_bounces).
bool Integrator::spawns_bounce(const PathVertex& path) const {
    return plan_.has(RayType::DiffuseBounce) && path.diffuse_depth < settings_.gi_bounces;
}

// The balance heuristic's weight of a light sample in direction wo at a rough point
// against the rough child that may take the same direction and see the light (`seen`:
// the light lights that child's kind; add_seen_lights weighs the child alike); 1 where no
// such child is made or light sampling draws no density there.
float Integrator::glossy_light_weight(const Light& light, const LightSample& sample, const Vec3f& origin,
                                      const GlossyPoint& point, const Vec3f& wo, bool seen) const {
    if (!light.weighs_rough_rays() || !seen || !spawns_rough_children(point.path)) return 1.0f;
    const float distance = light.type == LightType::Sun ? 1.0f : length(sample.to_light);
    const float light_density = light_pdf(light, origin, wo, distance);
    if (!(light_density > 0.0f)) return 1.0f;
    return balance_weight(light_density, point.lobes.pdf(wo));
}

// Queues a shadow ray that adds `radiance` if it reaches the light, or adds it at once for
// a light that casts no shadows.
void Integrator::add_shadow_ray(const Ray& ray, std::uint8_t coherent, const PathVertex& path, const Vec3f& radiance,
                                std::vector<float>& accum, bool casts_shadow, TileScratch& s) const {
    if (!casts_shadow) {
        add_rgb(accum, path.pixel, radiance);
        return;
    }
    s.shadows.push(ray, coherent, path);
    s.shadow_pixel.push_back(path.pixel);
    s.shadow_radiance.push_back(radiance);
}

// Traces a batch of occlusion rays (any-hit) and sets how much light each lets through.
// With transparent shadows (a material with alpha below 1), each blocked ray is then
// followed from its first blocker on: an alpha surface lets 1 - alpha through and the ray
// goes on past it (up to the crossings its path has left, as Cycles' transparent shadows),
// anything else blocks it. Shadow rays (light) and AO rays (the world's light) alike, so
// an alpha 0 surface is invisible to both. Rays nothing blocks cost what they cost without
// transparency; the followed ones are closest-hit queries, traced as incoherent batches.
void Integrator::trace_occlusion(RayType type, OcclusionBatch& batch, TileScratch& s, RayDispatcher& dispatcher,
                                 RayCounts& counts) const {
    const std::size_t n = batch.size();
    batch.blocked.resize(n);
    dispatcher.occluded(type, batch.rays, batch.coherent, batch.blocked, counts);
    batch.through.resize(n);
    for (std::size_t r = 0; r < n; ++r) batch.through[r] = batch.blocked[r] ? 0.0f : 1.0f;
    if (!plan_.transparent_shadows) return;
    s.through_index.clear();
    s.through_rays.clear();
    for (std::size_t r = 0; r < n; ++r) {
        if (!batch.blocked[r]) continue;
        batch.through[r] = 1.0f;  // until a blocker proves opaque
        s.through_index.push_back(static_cast<std::uint32_t>(r));
        s.through_rays.push_back(batch.rays[r]);
    }
    while (!s.through_rays.empty()) {
        s.through_coherent.assign(s.through_rays.size(), 0);
        s.through_hits.resize(s.through_rays.size());
        dispatcher.intersect(type, s.through_rays, s.through_coherent, s.through_hits, counts);
        s.next_through_index.clear();
        std::size_t kept = 0;
        std::optional<Material> scratch;  // the material of a hit with factor textures
        for (std::size_t k = 0; k < s.through_rays.size(); ++k) {
            const std::uint32_t r = s.through_index[k];
            const Hit& hit = s.through_hits[k];
            if (!hit.found()) continue;  // past the last alpha surface: the ray gets through
            const Material& m = hit_material(hit, scratch);
            if (!m.is_transparent() || batch.crossings[r] == 0) {  // blocked after all
                batch.through[r] = 0.0f;
                continue;
            }
            --batch.crossings[r];
            batch.through[r] *= m.transparency();
            if (!(batch.through[r] > 0.0f)) continue;
            s.next_through_index.push_back(r);
            s.through_rays[kept++] = continued_past(s.through_rays[k], hit.t);
        }
        s.through_rays.resize(kept);
        std::swap(s.through_index, s.next_through_index);
    }
}

// s.ao: the rays asked of s.ao_maker since it was cleared.
void Integrator::make_ao_rays(TileScratch& s) const {
    s.ao_maker.make(settings_.ao_distance, s.ao.rays, s.ao.crossings);
    s.ao.coherent.assign(s.ao.rays.size(), 0);
}

// Ambient occlusion: the world's light on a diffuse point, seen through N cosine-weighted
// rays of length ao_distance: albedo * world * (unblocked fraction). With `ao_pass` (the
// camera's points), the unblocked fraction is added to the AO pass too.
void Integrator::occlude_points(const TileRect& tile, std::uint32_t sample_index, std::vector<float>& accum,
                                TileScratch& s, RayDispatcher& dispatcher, RayCounts& counts,
                                std::vector<float>* ao_pass) const {
    if (!plan_.shading_ao || s.points.empty()) return;
    const std::uint32_t n = settings_.ao_samples;
    s.ao_maker.clear();
    for (const ShadePoint& point : s.points) {
        const SampleStream stream(settings_.seed, image_pixel(tile, point.path.pixel),
                                  stream_key(point.path.key, SampleUse::AmbientOcclusion));
        s.ao_maker.add(stream, sample_index, n, point.origin, point.shading_normal, point.normal,
                       OcclusionBatch::crossings_left(point.path));
    }
    make_ao_rays(s);
    trace_occlusion(RayType::AmbientOcclusion, s.ao, s, dispatcher, counts);
    const float per_ray = 1.0f / static_cast<float>(n);
    for (std::size_t k = 0; k < s.points.size(); ++k) {
        const ShadePoint& point = s.points[k];
        float open = 0.0f;  // a sum of 0s and 1s, exact, unless alpha surfaces let rays partly through
        for (std::uint32_t j = 0; j < n; ++j) open += s.ao.through[k * n + j];
        if (ao_pass) (*ao_pass)[point.path.pixel] += open * per_ray;
        // The world's light by a normal map's shadowing (the AO pass stays the surface's own
        // occlusion, as Cycles traces it without the material).
        float lit = open;
        if (!(point.smooth_normal == point.shading_normal)) {
            lit = 0.0f;
            for (std::uint32_t j = 0; j < n; ++j) {
                const std::size_t r = k * n + j;
                if (s.ao.through[r] > 0.0f) lit += s.ao.through[r] * point.bump_shadowing(s.ao.rays[r].dir);
            }
        }
        if (lit > 0.0f) add_rgb(accum, point.path.pixel, point.weight * shading_.world_color * (lit * per_ray));
    }
}

// One cosine-weighted GI ray per diffuse point that has bounces left; its throughput is
// the point's albedo weight (the cosine and 1/pi cancel against the sampling density).
void Integrator::spawn_bounces(const TileRect& tile, std::uint32_t sample_index, TileScratch& s) const {
    for (const ShadePoint& point : s.points) {
        if (!spawns_bounce(point.path)) continue;
        const SampleStream stream(settings_.seed, image_pixel(tile, point.path.pixel),
                                  stream_key(point.path.key, SampleUse::DiffuseBounce));
        float u1, u2;
        stream.sample(sample_index, u1, u2);
        PathVertex c = point.path;
        c.camera_line = 0;
        c.key = path_child_key(point.path.key, kBounceChild);
        c.diffuse_depth = static_cast<std::uint8_t>(point.path.diffuse_depth + 1);
        // Cosine-weighted about the shading normal, as Cycles' diffuse BSDF samples it, and,
        // as there, a direction that a bent normal puts below the facet ends the path (its
        // light is lost). Mirrored back above the facet instead, a coarse smooth sphere lit
        // by the world through one bounce came out 0.84 % brighter than in Cycles.
        const Vec3f dir = cosine_about(u1, u2, point.shading_normal);
        if (!(dot(dir, point.normal) > 0.0f)) continue;
        // A normal map's shadowing scales what the ray brings back (its density stays).
        const float shadowing = point.bump_shadowing(dir);
        if (!(shadowing > 0.0f)) continue;
        c.throughput = point.weight * shadowing;
        c.bsdf_pdf = cosine_about_pdf(point.shading_normal, normalize(dir));
        c.lights_seen = LightsSeen::None;  // and sampled the lights
        s.next_bounce.push({point.origin, dir, 0.0f, kInfinity}, c);
    }
}

}  // namespace tandem
