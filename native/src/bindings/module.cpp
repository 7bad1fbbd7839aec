// Python bindings of the native core: `tandem_core.Scene` for ray queries (tests and
// benchmarks) and `tandem_core.RenderJob` for tiled rendering (the Blender engine).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>

#include "../core/parallel.h"
#include "../core/parallel_probe.h"
#include "../render/tile_renderer.h"
#include "../scene/scene.h"
#include "../scene/trace_kernels.h"
#include "arrays.h"

namespace nb = nanobind;
using namespace nb::literals;

namespace tandem::bindings {
namespace {

// Largest image side accepted: beyond this the tile list and pixel buffers would need
// more memory than any machine we target, so it is rejected as bad input.
constexpr std::uint32_t kMaxImageSide = 65536;

// Largest vertex coordinate accepted: box extents, areas and SAH costs of larger values
// overflow float (areas reach 1e60 > 3.4e38), so they are rejected as bad input.
constexpr float kMaxCoordinate = 1e30f;
// More threads than this is a caller's mistake, not a machine.
constexpr unsigned kMaxThreads = 4096;

[[noreturn]] void fail(const std::string& message) { throw nb::value_error(message.c_str()); }

void check_threads(unsigned threads) {
    if (threads > kMaxThreads) fail("threads must be between 0 (all cores) and " + std::to_string(kMaxThreads));
}

struct LastTrace {
    std::string query, tree, mode;
    std::size_t rays = 0;
    unsigned threads = 1;
    unsigned bundle_size = kDefaultBundleSide;
    double seconds = 0.0;
    TraceStats stats;
    std::string isa;  // the kernels that traced it
};

// Python-facing scene: the native scene (shared with render jobs) and the stats of the
// last query made through this object.
struct PyScene {
    std::shared_ptr<Scene> scene;
    LastTrace last;
};

PyScene make_scene(nb::handle vertices_obj, nb::handle indices_obj, unsigned build_threads) {
    std::size_t vertex_rows = 0;
    std::vector<float> flat = float_rows(vertices_obj, "vertices", 3, vertex_rows);
    std::vector<Vec3f> vertices(vertex_rows);
    for (std::size_t i = 0; i < vertex_rows; ++i) {
        vertices[i] = {flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]};
        if (!all_finite(vertices[i])) {
            fail("vertices row " + std::to_string(i) + " is not finite (" + std::to_string(flat[3 * i]) + ", " +
                 std::to_string(flat[3 * i + 1]) + ", " + std::to_string(flat[3 * i + 2]) + ")");
        }
        const Vec3f magnitude = vabs(vertices[i]);
        if (std::max(std::max(magnitude.x, magnitude.y), magnitude.z) > kMaxCoordinate) {
            fail("vertices row " + std::to_string(i) + " is out of range: coordinates must lie within +-1e30");
        }
    }
    if (vertex_rows > std::numeric_limits<std::uint32_t>::max()) fail("too many vertices for 32-bit indices");
    std::size_t tri_rows = 0;
    std::vector<std::uint32_t> indices = index_rows(indices_obj, "indices", 3, tri_rows, vertex_rows, "vertex count");
    if (tri_rows >= std::numeric_limits<std::int32_t>::max()) fail("too many triangles for 32-bit primitive ids");
    return PyScene{std::make_shared<Scene>(std::move(vertices), std::move(indices), build_threads), {}};
}

// Ray arrays over the caller's buffers; the views keep them alive for the call.
struct RayInput {
    FloatView origins, directions, tmin, tmax;
    RayArrays arrays;
};

RayInput ray_input(nb::handle origins, nb::handle directions, nb::handle tmin, nb::handle tmax) {
    RayInput in;
    in.origins = float_rows_view(origins, "origins", 3);
    in.directions = float_rows_view(directions, "directions", 3);
    const std::size_t n = in.origins.rows;
    if (in.directions.rows != n) {
        fail("origins and directions must have the same number of rows, got " + std::to_string(n) + " and " +
             std::to_string(in.directions.rows));
    }
    in.tmin = float_per_row_view(tmin, "tmin", n);
    in.tmax = float_per_row_view(tmax, "tmax", n);
    in.arrays = {in.origins.data, in.directions.data, in.tmin.data, in.tmax.data,
                 in.tmin.scalar, in.tmax.scalar, n};
    return in;
}

template <class Fn>
void timed_query(PyScene& self, const char* query, const std::string& tree, const std::string& mode, unsigned threads,
                 unsigned bundle_size, std::size_t rays, Fn&& fn) {
    const TreeKind tree_kind = parse_tree(tree);
    const TraceMode trace_mode = parse_mode(mode);
    check_threads(threads);
    if (!valid_bundle_side(bundle_size)) {
        fail("bundle_size must be 4, 8 or 16 (rays per side of a bundle), got " + std::to_string(bundle_size));
    }
    TraceStats stats;
    std::chrono::steady_clock::time_point t0, t1;
    {
        nb::gil_scoped_release release;
        self.scene->tree_stats(tree_kind);  // build outside the timed region: a lazy build is not a trace cost
        t0 = std::chrono::steady_clock::now();
        fn(tree_kind, trace_mode, stats);
        t1 = std::chrono::steady_clock::now();
    }
    self.last = {query, tree, mode, rays, threads, bundle_size, std::chrono::duration<double>(t1 - t0).count(), stats,
                 active_trace_kernels().isa};
}

nb::dict intersect(PyScene& self, nb::handle origins, nb::handle directions, nb::handle tmin, nb::handle tmax,
                   const std::string& tree, const std::string& mode, unsigned threads, unsigned bundle_size) {
    const RayInput in = ray_input(origins, directions, tmin, tmax);
    const std::size_t n = in.arrays.count;
    HitArrays out{};
    nb::dict result;
    result["t"] = new_numpy(n, out.t);
    result["prim"] = new_numpy(n, out.prim);
    result["u"] = new_numpy(n, out.u);
    result["v"] = new_numpy(n, out.v);
    timed_query(self, "intersect", tree, mode, threads, bundle_size, n, [&](TreeKind t, TraceMode m, TraceStats& s) {
        self.scene->intersect(in.arrays, out, t, m, threads, s, bundle_size);
    });
    return result;
}

nb::object occluded(PyScene& self, nb::handle origins, nb::handle directions, nb::handle tmin, nb::handle tmax,
                    const std::string& tree, const std::string& mode, unsigned threads, unsigned bundle_size) {
    const RayInput in = ray_input(origins, directions, tmin, tmax);
    bool* out = nullptr;
    nb::object result = nb::cast(new_numpy(in.arrays.count, out));
    timed_query(self, "occluded", tree, mode, threads, bundle_size, in.arrays.count,
                [&](TreeKind t, TraceMode m, TraceStats& s) {
                    self.scene->occluded(in.arrays, out, t, m, threads, s, bundle_size);
                });
    return result;
}

nb::dict last_stats(const PyScene& self) {
    const LastTrace& l = self.last;
    const double per = l.rays ? 1.0 / static_cast<double>(l.rays) : 0.0;
    nb::dict d;
    d["query"] = l.query;
    d["tree"] = l.tree;
    d["mode"] = l.mode;
    d["threads"] = l.threads;
    d["bundle_size"] = l.bundle_size;
    d["isa"] = l.isa;
    d["rays"] = l.rays;
    d["traced_rays"] = l.stats.rays;
    d["box_tests"] = l.stats.box_tests;
    d["tri_tests"] = l.stats.tri_tests;
    d["box_tests_per_ray"] = static_cast<double>(l.stats.box_tests) * per;
    d["tri_tests_per_ray"] = static_cast<double>(l.stats.tri_tests) * per;
    d["frustum_tests"] = l.stats.frustum_tests;
    d["bundles"] = l.stats.bundles;
    d["bundle_fallbacks"] = l.stats.bundle_fallbacks;
    d["seconds"] = l.seconds;
    return d;
}

nb::dict tree_stats_dict(const TreeStats& s) {
    nb::dict d;
    d["tree"] = s.tree;
    d["seconds"] = s.seconds;
    d["build_threads"] = s.build_threads;
    d["parallel_subtrees"] = s.parallel_subtrees;
    d["bytes"] = s.bytes;
    d["nodes"] = s.nodes;
    d["leaves"] = s.leaves;
    d["tri_refs"] = s.tri_refs;
    d["max_depth"] = s.max_depth;
    d["mean_leaf_depth"] = s.mean_leaf_depth;
    d["mean_tris_per_leaf"] = s.mean_tris_per_leaf;
    if (s.sah_cost) d["sah_cost"] = *s.sah_cost;
    return d;
}

Vec3f vec3_item(nb::handle seq, const char* name) {
    std::size_t rows = 0;
    const std::vector<float> v = float_rows(nb::module_::import_("numpy").attr("reshape")(seq, nb::make_tuple(1, 3)), name, 3, rows);
    return {v[0], v[1], v[2]};
}

Camera make_camera(const nb::dict& cam) {
    for (const char* key : {"position", "right", "up", "back", "window"}) {
        if (!cam.contains(key)) fail(std::string("camera dict is missing '") + key + "'");
    }
    Camera c;
    c.position = vec3_item(cam["position"], "camera position");
    c.right = vec3_item(cam["right"], "camera right");
    c.up = vec3_item(cam["up"], "camera up");
    c.back = vec3_item(cam["back"], "camera back");
    const std::vector<float> window = float_per_row(cam["window"], "camera window", 4);
    c.x0 = window[0];
    c.x1 = window[1];
    c.y0 = window[2];
    c.y1 = window[3];
    c.orthographic = cam.contains("orthographic") && nb::cast<bool>(cam["orthographic"]);
    c.clip_start = cam.contains("clip_start") ? nb::cast<float>(cam["clip_start"]) : 0.0f;
    c.clip_end = cam.contains("clip_end") ? nb::cast<float>(cam["clip_end"]) : kInfinity;
    const bool finite = all_finite(c.position) && all_finite(c.right) && all_finite(c.up) && all_finite(c.back) &&
                        std::isfinite(c.x0) && std::isfinite(c.x1) && std::isfinite(c.y0) && std::isfinite(c.y1);
    if (!finite) fail("camera has non-finite values");
    if (!(c.x1 > c.x0) || !(c.y1 > c.y0)) fail("camera window must have x1 > x0 and y1 > y0");
    if (!(c.clip_start >= 0.0f) || !(c.clip_end > c.clip_start)) fail("camera clip range must satisfy 0 <= start < end");
    return c;
}

struct RenderJobArgs {
    std::shared_ptr<const Scene> scene;
    ShadingInputs shading;
    Camera camera;
    RenderSettings settings;
};

// Per-material surface inputs beyond the base colour; None leaves Material's defaults.
struct MaterialInputs {
    nb::handle metallic, transmission, ior, roughness, alpha, emission, multiscatter;
    nb::handle specular_ior_level, specular_tint;  // the specular layer over the base
    nb::handle emission_sampling;                  // emissive triangles sampled as lights
    nb::handle bump_map_correction;                // specular lobes' normal turned where it reflects too low
    nb::handle textures, base_color_texture, corner_uvs;  // image textures on the base colour
    nb::handle factor_textures, emission_texture;         // and on Roughness, Metallic, Alpha, Emission
    nb::handle normal_map, corner_tangents;               // tangent-space normal maps
    nb::handle bump;                                      // Bump nodes' heights
    nb::handle corner_coords;                             // Generated / Object texture coordinates
};

// Options of the tracer proper: strategy and which secondary ray types to trace.
struct TraceOptions {
    double time_limit;
    double noise_threshold;
    std::string strategy;
    std::uint32_t max_depth;
    std::uint32_t ao_samples;
    float ao_distance;
    std::uint32_t gi_bounces;
};

void read_material_inputs(const MaterialInputs& in, std::vector<Material>& materials) {
    const std::size_t count = materials.size();
    auto per_material = [&](nb::handle h, const char* name, auto&& assign) {
        if (h.is_none()) return;
        const std::vector<float> values = float_per_row(h, name, count);
        for (std::size_t m = 0; m < count; ++m) assign(materials[m], values[m], m);
    };
    auto unit_weight = [](const char* name, float Material::*field) {
        return [name, field](Material& mat, float w, std::size_t m) {
            if (!(w >= 0.0f && w <= 1.0f)) fail(std::string(name) + "[" + std::to_string(m) + "] must lie in [0, 1]");
            mat.*field = w;
        };
    };
    per_material(in.metallic, "metallic", unit_weight("metallic", &Material::metallic));
    per_material(in.transmission, "transmission", unit_weight("transmission", &Material::transmission));
    // Blender's Roughness and Alpha sockets are factors in [0, 1].
    per_material(in.roughness, "roughness", unit_weight("roughness", &Material::roughness));
    per_material(in.alpha, "alpha", unit_weight("alpha", &Material::alpha));
    if (!in.multiscatter.is_none()) {
        const std::vector<std::uint8_t> on = bool_per_row(in.multiscatter, "multiscatter", count);
        for (std::size_t m = 0; m < count; ++m) materials[m].multiscatter = on[m] != 0;
    }
    if (!in.emission_sampling.is_none()) {
        const std::vector<std::uint8_t> on = bool_per_row(in.emission_sampling, "emission_sampling", count);
        for (std::size_t m = 0; m < count; ++m) materials[m].emission_sampled = on[m] != 0;
    }
    if (!in.bump_map_correction.is_none()) {
        const std::vector<std::uint8_t> on = bool_per_row(in.bump_map_correction, "bump_map_correction", count);
        for (std::size_t m = 0; m < count; ++m) materials[m].bump_map_correction = on[m] != 0;
    }
    per_material(in.ior, "ior", [](Material& mat, float ior, std::size_t m) {
        // Blender's IOR sockets accept [1, 1000]; below 1 or non-finite is not a medium.
        if (!(ior >= 1.0f && ior <= kMaxIor)) fail("ior[" + std::to_string(m) + "] must lie in [1, 1000]");
        mat.ior = ior;
    });
    per_material(in.specular_ior_level, "specular_ior_level", [](Material& mat, float level, std::size_t m) {
        // Blender's Specular IOR Level socket accepts [0, inf): 0.5 keeps the IOR's F0.
        if (!(level >= 0.0f && std::isfinite(level))) {
            fail("specular_ior_level[" + std::to_string(m) + "] must be finite and >= 0");
        }
        mat.specular_ior_level = level;
    });
    auto colour_rows = [&](nb::handle h, const char* name, Vec3f Material::*field) {
        if (h.is_none()) return;
        std::size_t rows = 0;
        const std::vector<float> e = float_rows(h, name, 3, rows);
        if (rows != count) fail(std::string(name) + " must have one row per material (" + std::to_string(count) + ")");
        for (std::size_t m = 0; m < count; ++m) {
            const Vec3f c{e[3 * m], e[3 * m + 1], e[3 * m + 2]};
            if (!all_finite(c) || c.x < 0.0f || c.y < 0.0f || c.z < 0.0f) {
                fail(std::string(name) + " row " + std::to_string(m) + " must be finite and >= 0");
            }
            materials[m].*field = c;
        }
    };
    colour_rows(in.emission, "emission", &Material::emission);
    colour_rows(in.specular_tint, "specular_tint", &Material::specular_tint);
}

// A texture's "ops": dicts {"kind": "affine", "matrix": 3 x 3, "offset": (3,), "low": float,
// "high": float (optional clamp)}, {"kind": "grey"} (a colour into a float socket), or
// {"kind": "ramp", "table": (N >= 2, 3) for Fac 0 .. 1, "interpolate": bool}.
std::vector<TextureOp> read_texture_ops(nb::handle list, const std::string& at) {
    std::vector<TextureOp> ops;
    const nb::object numpy = nb::module_::import_("numpy");
    const auto finite_floats = [&](nb::handle h, std::size_t n, const std::string& name) {
        const nb::object a = numpy.attr("asarray")(h, "float64").attr("reshape")(-1);
        if (nb::cast<std::size_t>(a.attr("size")) != n) fail(name + " must have " + std::to_string(n) + " numbers");
        std::vector<float> out(n);
        for (std::size_t i = 0; i < n; ++i) {
            const double v = nb::cast<double>(a[nb::int_(i)]);
            if (!std::isfinite(v) || std::fabs(v) > std::numeric_limits<float>::max()) fail(name + " must be finite");
            out[i] = static_cast<float>(v);
        }
        return out;
    };
    std::size_t k = 0;
    for (nb::handle item : list) {
        const std::string op_at = at + "['ops'][" + std::to_string(k++) + "]";
        if (!nb::isinstance<nb::dict>(item) || !nb::borrow<nb::dict>(item).contains("kind")) {
            fail(op_at + " must be a dict with a 'kind'");
        }
        const nb::dict entry = nb::borrow<nb::dict>(item);
        const std::string kind = nb::cast<std::string>(entry["kind"]);
        TextureOp op;
        if (kind == "grey") {
            op.kind = TextureOp::Kind::Grey;
        } else if (kind == "affine") {
            if (!entry.contains("matrix") || !entry.contains("offset")) fail(op_at + " needs 'matrix' and 'offset'");
            const std::vector<float> m = finite_floats(entry["matrix"], 9, op_at + "['matrix']");
            const std::vector<float> b = finite_floats(entry["offset"], 3, op_at + "['offset']");
            std::copy(m.begin(), m.end(), op.matrix.begin());
            op.offset = {b[0], b[1], b[2]};
            if (entry.contains("low")) op.low = finite_floats(entry["low"], 1, op_at + "['low']")[0];
            if (entry.contains("high")) op.high = finite_floats(entry["high"], 1, op_at + "['high']")[0];
            if (!(op.low <= op.high)) fail(op_at + "['low'] must not exceed ['high']");
        } else if (kind == "ramp") {
            if (!entry.contains("table")) fail(op_at + " needs 'table', (N, 3) colours for Fac 0 .. 1");
            const nb::object table = numpy.attr("asarray")(entry["table"], "float64");
            const auto shape = nb::cast<nb::tuple>(table.attr("shape"));
            const std::size_t n = shape.size() == 2 && nb::cast<std::size_t>(shape[1]) == 3
                                      ? nb::cast<std::size_t>(shape[0])
                                      : 0;
            if (n < 2 || n > 4096) fail(op_at + "['table'] must have shape (N, 3) with 2 <= N <= 4096");
            const std::vector<float> t = finite_floats(table, 3 * n, op_at + "['table']");
            op.kind = TextureOp::Kind::Ramp;
            for (std::size_t i = 0; i < n; ++i) op.ramp.push_back({t[3 * i], t[3 * i + 1], t[3 * i + 2]});
            op.interpolate = !entry.contains("interpolate") || nb::cast<bool>(entry["interpolate"]);
        } else {
            fail(op_at + "['kind'] must be 'affine', 'grey' or 'ramp', got '" + kind + "'");
        }
        ops.push_back(std::move(op));
    }
    return ops;
}

// The procedural textures by their "kind" in a texture entry.
const std::map<std::string, TextureKind> kProceduralKinds = {
    {"checker", TextureKind::Checker}, {"noise", TextureKind::Noise}, {"gradient", TextureKind::Gradient},
    {"voronoi", TextureKind::Voronoi}, {"wave", TextureKind::Wave},   {"brick", TextureKind::Brick},
};

// An image texture's entry: "pixels" and its optional "extension", "interpolation" and
// "colorspace" (read_textures).
void read_image_texture(const nb::dict& entry, const std::string& at, Texture& texture) {
    const nb::object numpy = nb::module_::import_("numpy");
    if (!entry.contains("pixels")) fail(at + " needs 'pixels', a float array (H, W, 3 or 4)");
    const nb::object pixels = numpy.attr("asarray")(entry["pixels"], "float32");
    const auto shape = nb::cast<nb::tuple>(pixels.attr("shape"));
    const std::size_t channels = shape.size() == 3 ? nb::cast<std::size_t>(shape[2]) : 0;
    if (channels != 3 && channels != 4) fail(at + "['pixels'] must have shape (H, W, 3) or (H, W, 4)");
    const auto height = nb::cast<std::size_t>(shape[0]), width = nb::cast<std::size_t>(shape[1]);
    if (width == 0 || height == 0 || width > kMaxImageSide || height > kMaxImageSide) {
        fail(at + " must be between 1 and " + std::to_string(kMaxImageSide) + " texels per side");
    }
    const nb::object rows = pixels.attr("reshape")(-1, channels);
    const FloatView view = float_rows_view(rows, "texture pixels", channels);
    texture.width = static_cast<std::uint32_t>(width);
    texture.height = static_cast<std::uint32_t>(height);
    texture.texels.resize(width * height);
    for (std::size_t i = 0; i < texture.texels.size(); ++i) {
        const float* px = view.data + i * channels;
        texture.texels[i] = {px[0], px[1], px[2]};
        if (!all_finite(texture.texels[i])) fail(at + " has a non-finite texel at row " + std::to_string(i / width));
    }
    const std::string extension = entry.contains("extension") ? nb::cast<std::string>(entry["extension"]) : "repeat";
    if (extension == "repeat") texture.extension = TextureExtension::Repeat;
    else if (extension == "extend") texture.extension = TextureExtension::Extend;
    else if (extension == "clip") texture.extension = TextureExtension::Clip;
    else if (extension == "mirror") texture.extension = TextureExtension::Mirror;
    else fail(at + "['extension'] must be 'repeat', 'extend', 'clip' or 'mirror', got '" + extension + "'");
    const std::string interpolation =
        entry.contains("interpolation") ? nb::cast<std::string>(entry["interpolation"]) : "linear";
    if (interpolation == "linear") texture.interpolation = TextureInterpolation::Linear;
    else if (interpolation == "closest") texture.interpolation = TextureInterpolation::Closest;
    else if (interpolation == "cubic") texture.interpolation = TextureInterpolation::Cubic;
    else fail(at + "['interpolation'] must be 'linear', 'closest' or 'cubic', got '" + interpolation + "'");
    const std::string space = entry.contains("colorspace") ? nb::cast<std::string>(entry["colorspace"]) : "linear";
    if (space != "linear" && space != "srgb") fail(at + "['colorspace'] must be 'linear' or 'srgb', got '" + space + "'");
    texture.srgb = space == "srgb";
}

// A float of a procedural texture's entry, `fallback` when absent; finite.
float texture_float(const nb::dict& entry, const std::string& at, const char* key, float fallback) {
    if (!entry.contains(key)) return fallback;
    const double value = nb::cast<double>(entry[key]);
    if (!std::isfinite(value) || std::fabs(value) > std::numeric_limits<float>::max()) {
        fail(at + "['" + key + "'] must be finite");
    }
    return static_cast<float>(value);
}

// A colour of a procedural texture's entry into `out`, left as it is when absent; finite.
void texture_colour(const nb::dict& entry, const std::string& at, const char* key, Vec3f& out) {
    if (!entry.contains(key)) return;
    const std::string name = at + "['" + key + "']";
    out = vec3_item(entry[key], name.c_str());
    if (!all_finite(out)) fail(name + " must be finite");
}

// A procedural texture's entry: "output" ("color" or "fac": a Voronoi's Distance) and,
// for "brick", "color1", "color2", "mortar", "scale", "mortar_size", "mortar_smooth",
// "bias", "brick_width", "row_height", "offset", "offset_frequency", "squash",
// "squash_frequency"; for "wave", "wave" ('bands' or 'rings'), "direction", "profile", "scale", "distortion",
// "detail", "detail_scale", "detail_roughness", "phase"; for "voronoi", "scale", "detail", "roughness", "lacunarity", "exponent", "randomness",
// "normalize", "feature" ('f1' or 'f2') and "metric"; for "noise", its "noise" type
// (Blender's, lower case), "dimensions" (2 or 3), "offset" and "gain" too; for "gradient", its
// "gradient" type (Blender's, lower case); for "checker",
// "color1", "color2", "scale"; for "noise", "scale", "detail" (clamped to [0, 15]),
// "roughness" (to >= 0), "lacunarity", "distortion", "normalize" (Blender's defaults).
void read_procedural_texture(const nb::dict& entry, const std::string& at, Texture& texture) {
    const std::string output = entry.contains("output") ? nb::cast<std::string>(entry["output"]) : "color";
    if (output != "color" && output != "fac") fail(at + "['output'] must be 'color' or 'fac', got '" + output + "'");
    texture.fac_output = output == "fac";
    if (texture.kind == TextureKind::Checker) {
        texture_colour(entry, at, "color1", texture.checker_color1);
        texture_colour(entry, at, "color2", texture.checker_color2);
        texture.checker_scale = texture_float(entry, at, "scale", texture.checker_scale);
        return;
    }
    if (texture.kind == TextureKind::Gradient) {
        static constexpr std::pair<const char*, procedural::GradientType> kTypes[] = {
            {"linear", procedural::GradientType::Linear},
            {"quadratic", procedural::GradientType::Quadratic},
            {"easing", procedural::GradientType::Easing},
            {"diagonal", procedural::GradientType::Diagonal},
            {"spherical", procedural::GradientType::Spherical},
            {"quadratic_sphere", procedural::GradientType::QuadraticSphere},
            {"radial", procedural::GradientType::Radial},
        };
        const std::string type = entry.contains("gradient") ? nb::cast<std::string>(entry["gradient"]) : "linear";
        const auto found = std::find_if(std::begin(kTypes), std::end(kTypes),
                                        [&](const auto& t) { return type == t.first; });
        if (found == std::end(kTypes)) {
            fail(at + "['gradient'] must be 'linear', 'quadratic', 'easing', 'diagonal', 'spherical', "
                      "'quadratic_sphere' or 'radial', got '" + type + "'");
        }
        texture.gradient = found->second;
        return;
    }
    if (texture.kind == TextureKind::Brick) {
        procedural::BrickSettings& b = texture.brick;
        texture_colour(entry, at, "color1", b.color1);
        texture_colour(entry, at, "color2", b.color2);
        texture_colour(entry, at, "mortar", b.mortar);
        b.scale = texture_float(entry, at, "scale", b.scale);
        b.mortar_size = texture_float(entry, at, "mortar_size", b.mortar_size);
        b.mortar_smooth = texture_float(entry, at, "mortar_smooth", b.mortar_smooth);
        b.bias = texture_float(entry, at, "bias", b.bias);
        b.brick_width = texture_float(entry, at, "brick_width", b.brick_width);
        b.row_height = texture_float(entry, at, "row_height", b.row_height);
        b.offset = texture_float(entry, at, "offset", b.offset);
        b.squash = texture_float(entry, at, "squash", b.squash);
        const auto frequency = [&](const char* key, std::int32_t fallback) {
            if (!entry.contains(key)) return fallback;
            const auto value = nb::cast<std::int64_t>(entry[key]);
            if (value < 0 || value > 1000) fail(at + "['" + key + "'] must lie in [0, 1000]");
            return static_cast<std::int32_t>(value);
        };
        b.offset_frequency = frequency("offset_frequency", b.offset_frequency);
        b.squash_frequency = frequency("squash_frequency", b.squash_frequency);
        return;
    }
    if (texture.kind == TextureKind::Wave) {
        procedural::WaveSettings& w = texture.wave;
        const auto choice = [&](const char* key, const char* fallback) {
            return entry.contains(key) ? nb::cast<std::string>(entry[key]) : std::string(fallback);
        };
        const std::string type = choice("wave", "bands");
        if (type != "bands" && type != "rings") fail(at + "['wave'] must be 'bands' or 'rings', got '" + type + "'");
        w.type = type == "bands" ? procedural::WaveType::Bands : procedural::WaveType::Rings;
        const std::string direction = choice("direction", "x");
        if (direction == "x") w.direction = procedural::WaveDirection::X;
        else if (direction == "y") w.direction = procedural::WaveDirection::Y;
        else if (direction == "z") w.direction = procedural::WaveDirection::Z;
        else if (direction == (w.type == procedural::WaveType::Bands ? "diagonal" : "spherical")) {
            w.direction = procedural::WaveDirection::Other;
        } else {
            fail(at + "['direction'] must be 'x', 'y', 'z' or " +
                 (w.type == procedural::WaveType::Bands ? "'diagonal'" : "'spherical'") + ", got '" + direction + "'");
        }
        const std::string profile = choice("profile", "sin");
        if (profile == "sin") w.profile = procedural::WaveProfile::Sine;
        else if (profile == "saw") w.profile = procedural::WaveProfile::Saw;
        else if (profile == "tri") w.profile = procedural::WaveProfile::Triangle;
        else fail(at + "['profile'] must be 'sin', 'saw' or 'tri', got '" + profile + "'");
        w.scale = texture_float(entry, at, "scale", w.scale);
        w.distortion = texture_float(entry, at, "distortion", w.distortion);
        w.detail = std::clamp(texture_float(entry, at, "detail", w.detail), 0.0f, 15.0f);
        w.detail_scale = texture_float(entry, at, "detail_scale", w.detail_scale);
        w.detail_roughness = std::max(texture_float(entry, at, "detail_roughness", w.detail_roughness), 0.0f);
        w.phase = texture_float(entry, at, "phase", w.phase);
        return;
    }
    if (texture.kind == TextureKind::Voronoi) {
        procedural::VoronoiSettings& v = texture.voronoi;
        v.scale = texture_float(entry, at, "scale", v.scale);
        v.detail = std::clamp(texture_float(entry, at, "detail", v.detail), 0.0f, 15.0f);
        v.roughness = std::clamp(texture_float(entry, at, "roughness", v.roughness), 0.0f, 1.0f);
        v.lacunarity = texture_float(entry, at, "lacunarity", v.lacunarity);
        v.exponent = texture_float(entry, at, "exponent", v.exponent);
        v.randomness = std::clamp(texture_float(entry, at, "randomness", v.randomness), 0.0f, 1.0f);
        if (entry.contains("normalize")) v.normalize = nb::cast<bool>(entry["normalize"]);
        const std::string feature = entry.contains("feature") ? nb::cast<std::string>(entry["feature"]) : "f1";
        if (feature != "f1" && feature != "f2") fail(at + "['feature'] must be 'f1' or 'f2', got '" + feature + "'");
        v.feature = feature == "f1" ? procedural::VoronoiFeature::F1 : procedural::VoronoiFeature::F2;
        const std::string metric = entry.contains("metric") ? nb::cast<std::string>(entry["metric"]) : "euclidean";
        if (metric == "euclidean") v.metric = procedural::VoronoiMetric::Euclidean;
        else if (metric == "manhattan") v.metric = procedural::VoronoiMetric::Manhattan;
        else if (metric == "chebychev") v.metric = procedural::VoronoiMetric::Chebychev;
        else if (metric == "minkowski") v.metric = procedural::VoronoiMetric::Minkowski;
        else fail(at + "['metric'] must be 'euclidean', 'manhattan', 'chebychev' or 'minkowski', got '" + metric + "'");
        return;
    }
    procedural::NoiseSettings& n = texture.noise;
    n.scale = texture_float(entry, at, "scale", n.scale);
    n.detail = std::clamp(texture_float(entry, at, "detail", n.detail), 0.0f, 15.0f);
    n.roughness = std::max(texture_float(entry, at, "roughness", n.roughness), 0.0f);
    n.lacunarity = texture_float(entry, at, "lacunarity", n.lacunarity);
    n.distortion = texture_float(entry, at, "distortion", n.distortion);
    if (entry.contains("dimensions")) {
        const auto dimensions = nb::cast<std::int64_t>(entry["dimensions"]);
        if (dimensions != 2 && dimensions != 3) fail(at + "['dimensions'] must be 2 or 3");
        n.dimensions = static_cast<int>(dimensions);
    }
    n.offset = texture_float(entry, at, "offset", n.offset);
    n.gain = texture_float(entry, at, "gain", n.gain);
    if (entry.contains("normalize")) n.normalize = nb::cast<bool>(entry["normalize"]);
    const std::string type = entry.contains("noise") ? nb::cast<std::string>(entry["noise"]) : "fbm";
    if (type == "fbm") n.type = procedural::NoiseType::Fbm;
    else if (type == "multifractal") n.type = procedural::NoiseType::Multifractal;
    else if (type == "hybrid_multifractal") n.type = procedural::NoiseType::HybridMultifractal;
    else if (type == "ridged_multifractal") n.type = procedural::NoiseType::RidgedMultifractal;
    else if (type == "hetero_terrain") n.type = procedural::NoiseType::HeteroTerrain;
    else fail(at + "['noise'] must be 'fbm', 'multifractal', 'hybrid_multifractal', 'ridged_multifractal' or "
                   "'hetero_terrain', got '" + type + "'");
}

// `textures`: a list of dicts {"pixels": float array (H, W, 3 or 4), RGB(A), rows
// bottom-up; "extension": "repeat" (default), "extend", "clip" or "mirror";
// "interpolation": "linear" (default) or "closest"; "colorspace": "linear" (default) or
// "srgb" (decoded after interpolation); "source": "uv" (default: the point (u, v, 0)) or
// "coordinates" (corner_coords); "transform": optional 3 x 4 affine map of that point, the
// image read at x and y of M (p, 1); "ops": optional list of the steps applied to each
// decoded lookup in order (read_texture_ops)}. Alpha is ignored.
std::vector<Texture> read_textures(nb::handle list) {
    std::vector<Texture> textures;
    if (list.is_none()) return textures;
    const nb::object numpy = nb::module_::import_("numpy");
    std::size_t k = 0;
    for (nb::handle item : list) {
        const std::string at = "textures[" + std::to_string(k++) + "]";
        if (!nb::isinstance<nb::dict>(item)) fail(at + " must be a dict with 'pixels' and optional 'extension'");
        const nb::dict entry = nb::borrow<nb::dict>(item);
        Texture texture;
        const std::string kind = entry.contains("kind") ? nb::cast<std::string>(entry["kind"]) : "image";
        if (kind == "image") {
            read_image_texture(entry, at, texture);
        } else if (const auto procedural = kProceduralKinds.find(kind); procedural != kProceduralKinds.end()) {
            texture.kind = procedural->second;
            read_procedural_texture(entry, at, texture);
        } else {
            fail(at + "['kind'] must be 'image', 'checker', 'noise', 'gradient', 'voronoi', 'wave' or 'brick', got '" +
                 kind + "'");
        }
        if (entry.contains("transform") && !entry["transform"].is_none()) {
            const nb::object m = numpy.attr("asarray")(entry["transform"], "float64");
            const auto m_shape = nb::cast<nb::tuple>(m.attr("shape"));
            if (m_shape.size() != 2 || nb::cast<std::size_t>(m_shape[0]) != 3 || nb::cast<std::size_t>(m_shape[1]) != 4) {
                fail(at + "['transform'] must be a 3 x 4 affine map");
            }
            const nb::object flat = m.attr("reshape")(-1);
            for (std::size_t i = 0; i < 12; ++i) {
                const double value = nb::cast<double>(flat[nb::int_(i)]);
                if (!std::isfinite(value)) fail(at + "['transform'] must be finite");
                texture.transform[i] = value;
            }
            constexpr std::array<double, 12> kIdentity{1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0};
            texture.transformed = texture.transform != kIdentity;
        }
        const std::string source = entry.contains("source") ? nb::cast<std::string>(entry["source"]) : "uv";
        if (source == "uv") texture.source = TextureSource::Uv;
        else if (source == "coordinates") texture.source = TextureSource::Coordinates;
        else fail(at + "['source'] must be 'uv' or 'coordinates', got '" + source + "'");
        if (entry.contains("ops") && !entry["ops"].is_none()) texture.ops = read_texture_ops(entry["ops"], at);
        textures.push_back(std::move(texture));
    }
    return textures;
}

// Per-material texture indices (M,): -1 or an index into shading.textures.
void read_texture_indices(nb::handle h, const std::string& name, ShadingInputs& shading,
                          std::int32_t Material::*field) {
    const std::size_t count = shading.materials.size();
    const std::vector<float> index = float_per_row(h, name.c_str(), count);
    for (std::size_t m = 0; m < count; ++m) {
        const float t = index[m];
        if (t == -1.0f) continue;
        if (!(t >= 0.0f && t < static_cast<float>(shading.textures.size())) || t != std::floor(t)) {
            fail(name + "[" + std::to_string(m) + "] must be -1 or an index into textures (" +
                 std::to_string(shading.textures.size()) + " given)");
        }
        shading.materials[m].*field = static_cast<std::int32_t>(t);
    }
}

// The factor inputs an image may drive, by their key in `factor_textures`.
constexpr std::pair<const char*, std::int32_t Material::*> kFactorTextureInputs[] = {
    {"roughness", &Material::roughness_texture},
    {"metallic", &Material::metallic_texture},
    {"transmission", &Material::transmission_texture},
    {"alpha", &Material::alpha_texture},
    {"ior", &Material::ior_texture},
    {"specular_ior_level", &Material::specular_ior_level_texture},
    {"emission_strength", &Material::emission_strength_texture},
};

// The per-corner rows of `obj`, `cols` floats each, three per triangle in index-buffer
// order (corner_coords, corner_uvs, corner_tangents, corner_normals).
std::vector<float> corner_rows(nb::handle obj, const char* name, std::size_t cols, std::size_t triangles) {
    std::size_t corners = 0;
    std::vector<float> rows = float_rows(obj, name, cols, corners);
    if (corners != 3 * triangles) {
        fail(std::string(name) + " must have 3 rows per triangle (" + std::to_string(3 * triangles) + "), got " +
             std::to_string(corners));
    }
    return rows;
}

// `normal_map`: {"texture": (M,) indices (-1: none), "strength": (M,) optional, default 1}
// with `corner_tangents` (3T, 6): per corner the tangent and the bitangent (normal_map.h).
void read_normal_maps(const MaterialInputs& in, std::size_t triangles, ShadingInputs& shading) {
    if (!nb::isinstance<nb::dict>(in.normal_map)) {
        fail("normal_map must be a dict with 'texture' (M,) indices and optional 'strength' (M,)");
    }
    const nb::dict maps = nb::borrow<nb::dict>(in.normal_map);
    for (const auto& [key, value] : maps) {
        const std::string name = nb::isinstance<nb::str>(key) ? nb::cast<std::string>(key) : std::string();
        if (name != "texture" && name != "strength") {
            fail("normal_map keys must be 'texture' or 'strength', got " + nb::cast<std::string>(nb::repr(key)));
        }
    }
    if (!maps.contains("texture")) fail("normal_map needs 'texture', (M,) texture indices");
    read_texture_indices(maps["texture"], "normal_map['texture']", shading, &Material::normal_map_texture);
    const std::size_t count = shading.materials.size();
    if (maps.contains("strength")) {
        const std::vector<float> strength = float_per_row(maps["strength"], "normal_map['strength']", count);
        for (std::size_t m = 0; m < count; ++m) {
            // Blender's Strength socket accepts [0, 10].
            if (!(strength[m] >= 0.0f && strength[m] <= 10.0f)) {
                fail("normal_map['strength'][" + std::to_string(m) + "] must lie in [0, 10]");
            }
            shading.materials[m].normal_map_strength = strength[m];
        }
    }
    const bool mapped = std::any_of(shading.materials.begin(), shading.materials.end(),
                                    [](const Material& m) { return m.normal_map_texture >= 0; });
    if (!mapped) return;
    if (in.corner_tangents.is_none()) fail("a material with a normal map needs corner_tangents (3T, 6)");
    const std::vector<float> rows = corner_rows(in.corner_tangents, "corner_tangents", 6, triangles);
    const std::size_t corners = 3 * triangles;
    shading.corner_tangents.resize(corners);
    shading.corner_bitangents.resize(corners);
    for (std::size_t c = 0; c < corners; ++c) {
        const Vec3f t{rows[6 * c], rows[6 * c + 1], rows[6 * c + 2]};
        const Vec3f b{rows[6 * c + 3], rows[6 * c + 4], rows[6 * c + 5]};
        if (!all_finite(t) || !all_finite(b)) {
            fail("corner_tangents row " + std::to_string(c) + " must be a finite tangent and bitangent");
        }
        shading.corner_tangents[c] = t;
        shading.corner_bitangents[c] = b;
    }
}

// `bump`: {"texture": (M,) indices (-1: none), "strength": (M,) >= 0, default 1,
// "distance": (M,), default 0}; the triangles' edges (ShadingInputs::surface_du, surface_dv)
// come from the scene.
void read_bumps(const MaterialInputs& in, const Scene& scene, ShadingInputs& shading) {
    if (!nb::isinstance<nb::dict>(in.bump)) {
        fail("bump must be a dict with 'texture' (M,) indices and optional 'strength' and 'distance' (M,)");
    }
    const nb::dict bumps = nb::borrow<nb::dict>(in.bump);
    for (const auto& [key, value] : bumps) {
        const std::string name = nb::isinstance<nb::str>(key) ? nb::cast<std::string>(key) : std::string();
        if (name != "texture" && name != "strength" && name != "distance") {
            fail("bump keys must be 'texture', 'strength' or 'distance', got " + nb::cast<std::string>(nb::repr(key)));
        }
    }
    if (!bumps.contains("texture")) fail("bump needs 'texture', (M,) texture indices");
    read_texture_indices(bumps["texture"], "bump['texture']", shading, &Material::bump_texture);
    const std::size_t count = shading.materials.size();
    if (bumps.contains("strength")) {
        const std::vector<float> strength = float_per_row(bumps["strength"], "bump['strength']", count);
        for (std::size_t m = 0; m < count; ++m) {
            // Cycles takes any Strength >= 0 (above 1 the tilt is extrapolated).
            if (!(strength[m] >= 0.0f) || !std::isfinite(strength[m])) {
                fail("bump['strength'][" + std::to_string(m) + "] must be finite and >= 0");
            }
            shading.materials[m].bump_strength = strength[m];
        }
    }
    if (bumps.contains("distance")) {
        const std::vector<float> distance = float_per_row(bumps["distance"], "bump['distance']", count);
        for (std::size_t m = 0; m < count; ++m) {
            if (!std::isfinite(distance[m])) fail("bump['distance'][" + std::to_string(m) + "] must be finite");
            shading.materials[m].bump_distance = distance[m];
        }
    }
    const bool bumped = std::any_of(shading.materials.begin(), shading.materials.end(),
                                    [](const Material& m) { return m.bump_texture >= 0; });
    if (!bumped) return;
    const std::span<const Vec3f> vertices = scene.vertices();
    const std::span<const std::uint32_t> indices = scene.indices();
    const std::size_t triangles = scene.triangle_count();
    shading.surface_du.resize(triangles);
    shading.surface_dv.resize(triangles);
    for (std::size_t t = 0; t < triangles; ++t) {
        const Vec3f& p0 = vertices[indices[3 * t]];
        shading.surface_du[t] = vertices[indices[3 * t + 1]] - p0;
        shading.surface_dv[t] = vertices[indices[3 * t + 2]] - p0;
    }
}

void read_texture_inputs(const MaterialInputs& in, std::size_t triangles, ShadingInputs& shading) {
    shading.textures = read_textures(in.textures);
    if (!in.base_color_texture.is_none()) {
        read_texture_indices(in.base_color_texture, "base_color_texture", shading, &Material::base_color_texture);
    }
    if (!in.emission_texture.is_none()) {
        read_texture_indices(in.emission_texture, "emission_texture", shading, &Material::emission_texture);
    }
    if (!in.factor_textures.is_none()) {
        if (!nb::isinstance<nb::dict>(in.factor_textures)) {
            fail("factor_textures must be a dict of (M,) texture indices keyed 'roughness', 'metallic', "
                 "'transmission', 'alpha', 'ior', 'specular_ior_level' or 'emission_strength'");
        }
        for (const auto& [key, value] : nb::borrow<nb::dict>(in.factor_textures)) {
            const std::string name = nb::isinstance<nb::str>(key) ? nb::cast<std::string>(key) : std::string();
            const auto input = std::find_if(std::begin(kFactorTextureInputs), std::end(kFactorTextureInputs),
                                            [&](const auto& entry) { return name == entry.first; });
            if (input == std::end(kFactorTextureInputs)) {
                fail("factor_textures keys must be 'roughness', 'metallic', 'transmission', 'alpha', 'ior', "
                     "'specular_ior_level' or 'emission_strength', got " +
                     nb::cast<std::string>(nb::repr(key)));
            }
            read_texture_indices(value, "factor_textures['" + name + "']", shading, input->second);
        }
    }
    if (!in.normal_map.is_none()) read_normal_maps(in, triangles, shading);
    if (!in.corner_coords.is_none()) {
        const std::vector<float> coords = corner_rows(in.corner_coords, "corner_coords", 3, triangles);
        const std::size_t corners = 3 * triangles;
        shading.corner_coords.resize(corners);
        for (std::size_t c = 0; c < corners; ++c) {
            shading.corner_coords[c] = {coords[3 * c], coords[3 * c + 1], coords[3 * c + 2]};
            if (!all_finite(shading.corner_coords[c])) fail("corner_coords row " + std::to_string(c) + " is not finite");
        }
    }
    if (!in.corner_uvs.is_none()) {
        shading.corner_uvs = corner_rows(in.corner_uvs, "corner_uvs", 2, triangles);
        for (std::size_t i = 0; i < shading.corner_uvs.size(); ++i) {
            if (!std::isfinite(shading.corner_uvs[i])) fail("corner_uvs row " + std::to_string(i / 2) + " is not finite");
        }
    }
}

void apply_trace_options(const TraceOptions& o, RenderSettings& settings) {
    try {
        settings.strategy = parse_strategy(o.strategy);
    } catch (const std::invalid_argument& e) {
        fail(e.what());
    }
    if (o.max_depth > kMaxSpecularDepth) fail("max_depth must be at most " + std::to_string(kMaxSpecularDepth));
    if (o.ao_samples > kMaxAoSamples) fail("ao_samples must be at most " + std::to_string(kMaxAoSamples));
    if (o.gi_bounces > kMaxDiffuseBounces) fail("gi_bounces must be at most " + std::to_string(kMaxDiffuseBounces));
    if (!(o.ao_distance > 0.0f) || !std::isfinite(o.ao_distance)) fail("ao_distance must be finite and > 0");
    if (!(o.time_limit >= 0.0) || !std::isfinite(o.time_limit)) fail("time_limit must be finite and >= 0 (0 = none)");
    if (!(o.noise_threshold >= 0.0) || !std::isfinite(o.noise_threshold)) {
        fail("noise_threshold must be finite and >= 0 (0 = none)");
    }
    settings.time_limit = o.time_limit;
    settings.noise_threshold = o.noise_threshold;
    settings.max_depth = o.max_depth;
    settings.ao_samples = o.ao_samples;
    settings.ao_distance = o.ao_distance;
    settings.gi_bounces = o.gi_bounces;
}

// The keys of RenderJob's `lights` dict: required first, then optional ones with their defaults.
constexpr const char* kLightKeys[] = {"type",      "position",   "color",   "direction", "axis_u",      "radius",
                                      "sphere",    "spot_size",  "spot_blend", "angle",  "size",        "ellipse",
                                      "cast_shadow", "diffuse",  "glossy",  "transmission", "camera", "mis"};

LightType parse_light_type(const std::string& name, std::size_t l) {
    if (name == "point") return LightType::Point;
    if (name == "spot") return LightType::Spot;
    if (name == "sun") return LightType::Sun;
    if (name == "area") return LightType::Area;
    fail("lights['type'][" + std::to_string(l) + "] must be 'point', 'spot', 'sun' or 'area', got '" + name + "'");
}

// Lights from a dict of per-light arrays (None: no lights). Every value is checked and a
// bad one raises ValueError naming the key and the light.
std::vector<Light> read_lights(nb::handle obj) {
    std::vector<Light> lights;
    if (obj.is_none()) return lights;
    if (!nb::isinstance<nb::dict>(obj)) fail("lights must be None or a dict of per-light arrays");
    const nb::dict d = nb::borrow<nb::dict>(obj);
    for (auto item : d) {
        const std::string key = nb::cast<std::string>(nb::str(item.first));
        if (std::find_if(std::begin(kLightKeys), std::end(kLightKeys), [&](const char* k) { return key == k; }) ==
            std::end(kLightKeys)) {
            fail("lights has an unknown key '" + key + "'");
        }
    }
    for (const char* key : {"type", "position", "color"}) {
        if (!d.contains(key)) fail(std::string("lights is missing '") + key + "'");
    }
    std::vector<std::string> types;
    for (nb::handle t : nb::iter(d["type"])) {
        if (!nb::isinstance<nb::str>(t)) fail("lights['type'] must be a sequence of strings");
        types.push_back(nb::cast<std::string>(t));
    }
    const std::size_t count = types.size();
    auto name_of = [](const char* key) { return std::string("lights['") + key + "']"; };
    auto rows3 = [&](const char* key, const Vec3f& fallback) {
        std::vector<Vec3f> out(count, fallback);
        if (!d.contains(key)) return out;
        std::size_t rows = 0;
        const std::string name = name_of(key);
        const std::vector<float> v = float_rows(d[key], name.c_str(), 3, rows);
        if (rows != count) fail(name + " must have one row per light (" + std::to_string(count) + ")");
        for (std::size_t l = 0; l < count; ++l) {
            out[l] = {v[3 * l], v[3 * l + 1], v[3 * l + 2]};
            if (!all_finite(out[l])) fail(name + " row " + std::to_string(l) + " is not finite");
        }
        return out;
    };
    auto per_light = [&](const char* key, float fallback) {
        if (!d.contains(key)) return std::vector<float>(count, fallback);
        const std::string name = name_of(key);
        std::vector<float> v = float_per_row(d[key], name.c_str(), count);
        for (std::size_t l = 0; l < count; ++l) {
            if (!std::isfinite(v[l])) fail(name + "[" + std::to_string(l) + "] is not finite");
        }
        return v;
    };
    auto flags = [&](const char* key, bool fallback) {
        if (!d.contains(key)) return std::vector<std::uint8_t>(count, fallback ? 1 : 0);
        return bool_per_row(d[key], name_of(key).c_str(), count);
    };
    const std::vector<Vec3f> position = rows3("position", Vec3f(0.0f));
    const std::vector<Vec3f> color = rows3("color", Vec3f(0.0f));
    const std::vector<Vec3f> direction = rows3("direction", Vec3f(0.0f, 0.0f, -1.0f));
    const std::vector<Vec3f> axis_u = rows3("axis_u", Vec3f(1.0f, 0.0f, 0.0f));
    const std::vector<float> radius = per_light("radius", 0.0f);
    const std::vector<float> spot_size = per_light("spot_size", std::numbers::pi_v<float> / 4.0f);
    const std::vector<float> spot_blend = per_light("spot_blend", 0.15f);
    const std::vector<float> angle = per_light("angle", 0.0f);
    const std::vector<std::uint8_t> sphere = flags("sphere", false);
    const std::vector<std::uint8_t> ellipse = flags("ellipse", false);
    const std::vector<std::uint8_t> shadow = flags("cast_shadow", true);
    // Cycles' ray visibility of a light: which closures it lights.
    const std::vector<std::uint8_t> lights_diffuse = flags("diffuse", true);
    const std::vector<std::uint8_t> lights_glossy = flags("glossy", true);
    const std::vector<std::uint8_t> lights_transmission = flags("transmission", true);
    const std::vector<std::uint8_t> seen_by_camera = flags("camera", false);
    const std::vector<std::uint8_t> mis = flags("mis", true);
    std::vector<float> size(2 * count, 1.0f);
    if (d.contains("size")) {
        std::size_t rows = 0;
        size = float_rows(d["size"], "lights['size']", 2, rows);
        if (rows != count) fail("lights['size'] must have one row per light (" + std::to_string(count) + ")");
    }
    constexpr float kPi = std::numbers::pi_v<float>;
    for (std::size_t l = 0; l < count; ++l) {
        const std::string at = "[" + std::to_string(l) + "]";
        Light light;
        light.type = parse_light_type(types[l], l);
        light.position = position[l];
        light.emission = color[l];
        if (color[l].x < 0.0f || color[l].y < 0.0f || color[l].z < 0.0f) {
            fail("lights['color'] row " + std::to_string(l) + " must be >= 0");
        }
        light.cast_shadow = shadow[l] != 0;
        light.lights_diffuse = lights_diffuse[l] != 0;
        light.lights_glossy = lights_glossy[l] != 0;
        light.lights_transmission = lights_transmission[l] != 0;
        light.seen_by_camera = seen_by_camera[l] != 0;
        light.mis = mis[l] != 0;
        const float dir_len = length(direction[l]);
        if (light.type != LightType::Point) {
            if (!(dir_len > 0.0f) || !std::isfinite(dir_len)) {
                fail("lights['direction'] row " + std::to_string(l) + " must be non-zero");
            }
            light.direction = direction[l] / dir_len;
        }
        switch (light.type) {
            case LightType::Point:
            case LightType::Spot:
                if (!(radius[l] >= 0.0f)) fail("lights['radius']" + at + " must be >= 0");
                light.radius = radius[l];
                light.sphere = sphere[l] != 0;
                if (light.type == LightType::Spot) {
                    if (!(spot_size[l] > 0.0f && spot_size[l] <= kPi)) {
                        fail("lights['spot_size']" + at + " must lie in (0, pi]");
                    }
                    if (!(spot_blend[l] >= 0.0f && spot_blend[l] <= 1.0f)) {
                        fail("lights['spot_blend']" + at + " must lie in [0, 1]");
                    }
                    light.cos_half_spot = std::cos(0.5f * spot_size[l]);
                    const float span = (1.0f - light.cos_half_spot) * spot_blend[l];
                    light.spot_smooth = span > 0.0f ? 1.0f / span : 0.0f;
                }
                break;
            case LightType::Sun:
                if (!(angle[l] >= 0.0f && angle[l] <= kPi)) fail("lights['angle']" + at + " must lie in [0, pi]");
                light.sun_half_angle = 0.5f * angle[l];
                break;
            case LightType::Area: {
                const float su = size[2 * l], sv = size[2 * l + 1];
                if (!(su >= 0.0f && sv >= 0.0f) || !std::isfinite(su) || !std::isfinite(sv)) {
                    fail("lights['size'] row " + std::to_string(l) + " must be finite and >= 0");
                }
                light.size_u = su;
                light.size_v = sv;
                light.ellipse = ellipse[l] != 0;
                // The in-plane axes: axis_u made orthogonal to the direction, axis_v completing them.
                const Vec3f u = axis_u[l] - light.direction * dot(axis_u[l], light.direction);
                const float u_len = length(u);
                if (!(u_len > 1e-6f * length(axis_u[l]))) {
                    fail("lights['axis_u'] row " + std::to_string(l) +
                         " must be non-zero and not parallel to the direction");
                }
                light.axis_u = u / u_len;
                light.axis_v = normalize(cross(light.direction, light.axis_u));
                break;
            }
        }
        lights.push_back(light);
    }
    return lights;
}

// The render passes RenderJob can compute besides Combined, by their Python names.
constexpr const char* kPassNames[] = {"depth", "normal", "ao"};

PassSet read_passes(nb::handle obj) {
    PassSet passes;
    if (obj.is_none()) return passes;
    if (nb::isinstance<nb::str>(obj)) fail("passes must be a sequence of pass names, e.g. ('depth', 'normal', 'ao')");
    for (nb::handle item : nb::iter(obj)) {
        if (!nb::isinstance<nb::str>(item)) fail("passes must be a sequence of pass names (strings)");
        const std::string name = nb::cast<std::string>(item);
        if (name == "depth") {
            passes.depth = true;
        } else if (name == "normal") {
            passes.normal = true;
        } else if (name == "ao") {
            passes.ao = true;
        } else {
            fail("passes: unknown pass '" + name + "' (known: 'depth', 'normal', 'ao')");
        }
    }
    return passes;
}

// The region of a border render: None for the whole image, else (x, y, w, h) in pixels,
// rows bottom-up, inside the image.
void read_region(nb::handle obj, RenderSettings& settings) {
    if (obj.is_none()) return;
    std::vector<long long> v;
    for (nb::handle item : nb::iter(obj)) {
        if (!nb::isinstance<nb::int_>(item)) fail("region must be None or (x, y, w, h) in whole pixels");
        v.push_back(nb::cast<long long>(item));
    }
    if (v.size() != 4) fail("region must be None or (x, y, w, h) in whole pixels");
    const long long width = settings.width, height = settings.height;
    if (v[0] < 0 || v[1] < 0 || v[2] < 1 || v[3] < 1 || v[0] + v[2] > width || v[1] + v[3] > height) {
        fail("region (" + std::to_string(v[0]) + ", " + std::to_string(v[1]) + ", " + std::to_string(v[2]) + ", " +
             std::to_string(v[3]) + ") must have w, h >= 1 and lie inside the " + std::to_string(width) + "x" +
             std::to_string(height) + " image");
    }
    settings.region_x = static_cast<std::uint32_t>(v[0]);
    settings.region_y = static_cast<std::uint32_t>(v[1]);
    settings.region_w = static_cast<std::uint32_t>(v[2]);
    settings.region_h = static_cast<std::uint32_t>(v[3]);
}

RenderJobArgs render_job_args(const PyScene& scene, std::uint32_t width, std::uint32_t height,
                              const nb::dict& camera, nb::handle base_colors, const MaterialInputs& material_inputs,
                              nb::handle triangle_material, nb::handle lights, nb::handle world_color,
                              nb::handle corner_normals, nb::handle terminator_offset,
                              std::uint32_t samples, std::uint32_t seed, unsigned threads, std::uint32_t tile_size,
                              bool transparent_background, const TraceOptions& trace_options, nb::handle passes,
                              float pass_alpha_threshold, nb::handle region) {
    if (width == 0 || height == 0 || width > kMaxImageSide || height > kMaxImageSide) {
        fail("image size must be between 1 and " + std::to_string(kMaxImageSide) + " pixels per side, got " +
             std::to_string(width) + "x" + std::to_string(height));
    }
    if (samples == 0) fail("samples must be at least 1");
    check_threads(threads);
    if (tile_size == 0) fail("tile_size must be at least 1");

    ShadingInputs shading;
    std::size_t material_count = 0;
    const std::vector<float> colors = float_rows(base_colors, "base_colors", 3, material_count);
    if (material_count == 0) fail("base_colors needs at least one material");
    for (std::size_t m = 0; m < material_count; ++m) {
        const Vec3f c{colors[3 * m], colors[3 * m + 1], colors[3 * m + 2]};
        if (!all_finite(c)) fail("base_colors row " + std::to_string(m) + " is not finite");
        Material material;
        material.base_color = c;
        shading.materials.push_back(material);
    }
    read_material_inputs(material_inputs, shading.materials);
    read_texture_inputs(material_inputs, scene.scene->triangle_count(), shading);
    if (!material_inputs.bump.is_none()) read_bumps(material_inputs, *scene.scene, shading);
    std::size_t tri_rows = 0;
    shading.triangle_material =
        index_rows(triangle_material, "triangle_material", 1, tri_rows, material_count, "material count");
    if (tri_rows != scene.scene->triangle_count()) {
        fail("triangle_material must have one entry per triangle (" + std::to_string(scene.scene->triangle_count()) +
             "), got " + std::to_string(tri_rows));
    }
    shading.lights = read_lights(lights);
    shading.world_color = vec3_item(world_color, "world_color");
    if (!all_finite(shading.world_color)) fail("world_color is not finite");
    if (!corner_normals.is_none()) {
        const std::vector<float> normals = corner_rows(corner_normals, "corner_normals", 3, scene.scene->triangle_count());
        const std::size_t corners = normals.size() / 3;
        shading.corner_normals.resize(corners);
        for (std::size_t c = 0; c < corners; ++c) {
            shading.corner_normals[c] = {normals[3 * c], normals[3 * c + 1], normals[3 * c + 2]};
        }
    }
    if (!terminator_offset.is_none()) {
        const std::size_t triangles = scene.scene->triangle_count();
        shading.terminator_offset = float_per_row(terminator_offset, "terminator_offset", triangles);
        for (std::size_t t = 0; t < triangles; ++t) {
            // Blender's Geometry Offset is a factor in [0, 1].
            const float cutoff = shading.terminator_offset[t];
            if (!(cutoff >= 0.0f && cutoff <= 1.0f)) fail("terminator_offset[" + std::to_string(t) + "] must lie in [0, 1]");
        }
    }

    RenderSettings settings;
    settings.width = width;
    settings.height = height;
    settings.samples = samples;
    settings.seed = seed;
    settings.threads = threads;
    settings.tile_size = tile_size;
    settings.transparent_background = transparent_background;
    apply_trace_options(trace_options, settings);
    settings.passes = read_passes(passes);
    // Blender's View Layer Alpha Threshold is a factor in [0, 1].
    if (!(pass_alpha_threshold >= 0.0f && pass_alpha_threshold <= 1.0f)) fail("pass_alpha_threshold must lie in [0, 1]");
    settings.passes.alpha_threshold = pass_alpha_threshold;
    read_region(region, settings);
    return {scene.scene, std::move(shading), make_camera(camera), settings};
}

nb::list wait_tiles(RenderJob& job, double timeout) {
    std::vector<RenderedTile> tiles;
    {
        nb::gil_scoped_release release;
        tiles = job.wait_tiles(timeout);
    }
    nb::list out;
    for (RenderedTile& t : tiles) {
        nb::dict passes;
        if (!t.depth.empty()) passes["depth"] = to_numpy_image(std::move(t.depth), t.rect.h, t.rect.w, 1);
        if (!t.normal.empty()) passes["normal"] = to_numpy_image(std::move(t.normal), t.rect.h, t.rect.w, 3);
        if (!t.ao.empty()) {
            std::vector<float> grey(3 * t.ao.size());  // AO as grey RGB, as Cycles' AO pass
            for (std::size_t i = 0; i < t.ao.size(); ++i) grey[3 * i] = grey[3 * i + 1] = grey[3 * i + 2] = t.ao[i];
            passes["ao"] = to_numpy_image(std::move(grey), t.rect.h, t.rect.w, 3);
        }
        out.append(nb::make_tuple(t.rect.x, t.rect.y, t.rect.w, t.rect.h,
                                  to_numpy_image(std::move(t.rgba), t.rect.h, t.rect.w, 4), t.samples, passes));
    }
    return out;
}

nb::dict tree_report(const Scene& scene, TreeKind tree) {
    nb::dict d;
    const std::optional<TreeStats> stats = scene.stats_if_built(tree);
    d["built"] = stats.has_value();
    d["seconds"] = stats ? stats->seconds : 0.0;
    d["bytes"] = stats ? stats->bytes : 0;
    return d;
}


// One ray type's counts: totals, plus the route(s) its rays took. "tree" and "mode" join
// the routes' names with '+' when a type was split (coherent bundles and the rest).
nb::dict ray_type_report(const RayTypeCounts& c) {
    nb::list routes;
    std::string trees, modes;
    auto join = [](std::string& list, const std::string& name) {
        if (list.find(name) == std::string::npos) list += (list.empty() ? "" : "+") + name;
    };
    for (std::size_t t = 0; t < kTreeCount; ++t) {
        for (std::size_t m = 0; m < kModeCount; ++m) {
            if (c.rays[t][m] == 0) continue;
            nb::dict r;
            r["tree"] = tree_name(static_cast<TreeKind>(t));
            r["mode"] = mode_name(static_cast<TraceMode>(m));
            r["rays"] = c.rays[t][m];
            r["seconds"] = c.seconds[t][m];
            routes.append(r);
            join(trees, tree_name(static_cast<TreeKind>(t)));
            join(modes, mode_name(static_cast<TraceMode>(m)));
        }
    }
    nb::dict d;
    const double seconds = c.total_seconds();
    d["rays"] = c.total_rays();
    d["seconds"] = seconds;
    d["mrays_per_s"] = seconds > 0.0 ? static_cast<double>(c.total_rays()) / seconds * 1e-6 : 0.0;
    d["tree"] = trees;
    d["mode"] = modes;
    d["routes"] = routes;
    return d;
}

nb::dict render_stats(const RenderJob& job) {
    const RenderStats s = job.stats();
    const double seconds = s.render_seconds;
    const std::uint64_t rays = s.rays.total_rays();
    nb::dict d;
    d["isa"] = active_trace_kernels().isa;
    d["primary_rays"] = s.rays.of(RayType::Primary).total_rays();
    d["shadow_rays"] = s.rays.of(RayType::Shadow).total_rays();
    d["rays"] = rays;
    d["box_tests"] = s.rays.trace.box_tests;
    d["tri_tests"] = s.rays.trace.tri_tests;
    d["build_seconds"] = s.build_seconds;
    d["emitter_triangles"] = s.emitter_triangles;
    d["render_seconds"] = seconds;
    d["mrays_per_s"] = seconds > 0.0 ? static_cast<double>(rays) / seconds * 1e-6 : 0.0;
    d["tiles_done"] = s.tiles_done;
    d["tiles_total"] = s.tiles_total;
    d["threads"] = s.threads;
    d["cancelled"] = s.cancelled;
    d["finished"] = s.finished;
    d["error"] = s.error;
    const double estimate = s.estimated_error();
    d["estimated_error"] = estimate >= 0.0 ? nb::cast(estimate) : nb::none();
    d["samples_done"] = s.samples_done;
    d["progress"] = s.progress;
    d["stop_reason"] = stop_reason_name(s.stop_reason);
    nb::list passes;
    for (const PassRecord& pass : s.passes) {
        nb::dict r;
        r["samples"] = pass.samples;
        r["seconds"] = pass.seconds;
        r["estimated_error"] = pass.estimated_error >= 0.0 ? nb::cast(pass.estimated_error) : nb::none();
        r["rays"] = pass.rays;
        passes.append(r);
    }
    d["passes"] = passes;
    d["strategy"] = strategy_name(job.settings().strategy);
    nb::list computed;
    computed.append("combined");
    const PassSet& on = job.settings().passes;
    const bool flags[] = {on.depth, on.normal, on.ao};
    for (std::size_t k = 0; k < std::size(kPassNames); ++k) {
        if (flags[k]) computed.append(kPassNames[k]);
    }
    d["passes_computed"] = computed;
    const RenderSettings& rs = job.settings();
    d["region"] = nb::make_tuple(rs.region_x, rs.region_y, rs.region_w, rs.region_h);
    nb::dict trees;
    for (const TreeKind tree : {TreeKind::Bvh, TreeKind::Bsp}) trees[tree_name(tree)] = tree_report(job.scene(), tree);
    d["trees"] = trees;
    nb::dict types;
    for (std::size_t t = 0; t < kRayTypeCount; ++t) {
        const RayType type = static_cast<RayType>(t);
        if (job.plan().has(type) || s.rays.of(type).total_rays() > 0) types[ray_type_name(type)] = ray_type_report(s.rays.of(type));
    }
    d["ray_types"] = types;
    nb::list left_out;
    for (const std::string& reason : job.plan().left_out) left_out.append(reason);
    d["left_out"] = left_out;
    return d;
}

}  // namespace
}  // namespace tandem::bindings

NB_MODULE(tandem_core, m) {
    using namespace tandem;
    using namespace tandem::bindings;
    m.doc() = "Tandem's native core: coupled BSP/BVH packet ray tracing.";
    m.attr("__version__") = "0.1.0";
    m.def("build_info", [] {
        nb::dict d;
#if defined(__clang__)
        d["compiler"] = std::string("clang ") + __clang_version__;
#elif defined(__GNUC__)
        d["compiler"] = std::string("gcc ") + __VERSION__;
#else
        d["compiler"] = "unknown";
#endif
        // The trace kernels in use, chosen at run time (TANDEM_ISA or use_isa() override).
        const IsaChoice isa = isa_choice();
        d["isa"] = isa.active;
        d["isa_requested"] = isa.requested;
        d["isa_compiled"] = isa.compiled;
        d["isa_supported"] = isa.supported;
        d["isa_note"] = isa.note;
        d["wide_packet_width"] = active_trace_kernels().wide_packet_width;  // rays in a mode='wide' packet
        static constexpr std::pair<const char*, const char*> kNames[] = {
            {"sse42", "SSE4.2 (x86-64-v2)"}, {"avx2", "AVX2 (x86-64-v3)"}, {"avx512", "AVX-512 (x86-64-v4)"},
            {"generic", "portable scalar"}};
        for (const auto& [key, name] : kNames) {
            if (isa.active == key) d["simd"] = name;
        }
#if defined(__SANITIZE_ADDRESS__)
        d["sanitized"] = true;
#else
        d["sanitized"] = false;
#endif
        d["hardware_threads"] = hardware_threads();
        return d;
    }, "Compiler, SIMD instruction set and build flags of this module, for benchmark reports.");
    {
        nb::list keys;
        for (const char* key : kLightKeys) keys.append(key);
        m.attr("LIGHT_KEYS") = nb::tuple(keys);
        nb::list passes;
        for (const char* name : kPassNames) passes.append(name);
        m.attr("PASS_NAMES") = nb::tuple(passes);
    }
    m.def("hardware_threads", &hardware_threads, "Number of hardware threads the renderer uses by default.");
    m.def(
        "parallel_probe",
        [](unsigned threads, std::uint64_t steps) {
            check_threads(threads);
            if (steps > kMaxProbeSteps) fail("steps must be at most " + std::to_string(kMaxProbeSteps));
            nb::gil_scoped_release release;
            return parallel_probe_seconds(threads, steps);
        },
        "threads"_a, "steps"_a = 20'000'000,
        "Wall seconds of `steps` steps of integer work on each of `threads` threads (0 = all cores), which "
        "share no memory: (1-thread seconds) / (N-thread seconds) * N is the speedup the machine gives such "
        "work at this moment, a reference for benchmark reports.");
    m.def(
        "route",
        [](const std::string& strategy, const std::string& ray_type, bool coherent) {
            Strategy parsed;
            try {
                parsed = parse_strategy(strategy);
            } catch (const std::invalid_argument& e) {
                fail(e.what());
            }
            for (const RayType type : {RayType::Primary, RayType::Shadow, RayType::Secondary,
                                       RayType::AmbientOcclusion, RayType::DiffuseBounce}) {
                if (ray_type == ray_type_name(type)) {
                    const TraceRoute r = route(parsed, type, coherent, active_trace_kernels().wide_packet_width);
                    return nb::make_tuple(tree_name(r.tree), mode_name(r.mode));
                }
            }
            fail("unknown ray type '" + ray_type + "' (primary, shadow, secondary, ao, gi)");
        },
        "strategy"_a, "ray_type"_a, "coherent"_a = false,
        "(tree, mode) the renderer's dispatcher sends `ray_type` rays to under `strategy` with the kernels in use "
        "('coupled': the paper's Fig. 5 with 4-wide SIMD, the BVH's wide packets where they measured faster "
        "with 8 or 16 lanes); `coherent`: a shadow or secondary bundle whose rays are coherent.");
    m.def(
        "use_isa",
        [](const std::string& isa) {
            try {
                use_isa(isa);
            } catch (const std::invalid_argument& e) {
                fail(e.what());
            }
            return isa_choice().active;
        },
        "isa"_a,
        "Traces with the kernels of `isa` ('sse42', 'avx2', 'avx512', or 'auto' for the widest this CPU runs) "
        "from now on; returns the ISA in use. ValueError for one not compiled in or not supported here. "
        "The TANDEM_ISA environment variable sets the same at import.");

    nb::class_<PyScene>(m, "Scene", "An indexed triangle mesh with lazily built acceleration trees.")
        .def("__init__",
             [](PyScene* self, nb::handle vertices, nb::handle indices, unsigned build_threads) {
                 new (self) PyScene(make_scene(vertices, indices, build_threads));
             },
             "vertices"_a, "indices"_a, "build_threads"_a = 0u,
             "vertices: float array (N, 3); indices: integer array (M, 3) of vertex indices. build_threads: "
             "threads the lazy tree builds may use (0 = all cores); the trees are the same for any count.")
        .def_prop_ro("triangle_count", [](const PyScene& s) { return s.scene->triangle_count(); })
        .def_prop_ro("vertex_count", [](const PyScene& s) { return s.scene->vertex_count(); })
        .def("intersect", &intersect, "origins"_a, "directions"_a, "tmin"_a = 0.0f, "tmax"_a = kInfinity,
             "tree"_a = "bvh", "mode"_a = "single", "threads"_a = 1u, "bundle_size"_a = kDefaultBundleSide,
             "Closest hits: dict of numpy arrays t (inf on miss), prim (int32, -1 on miss), u, v. mode 'bundle' "
             "groups bundle_size^2 consecutive rays (4, 8 or 16 per side; packets of 4 consecutive rays).")
        .def("occluded", &occluded, "origins"_a, "directions"_a, "tmin"_a = 0.0f, "tmax"_a = kInfinity,
             "tree"_a = "bvh", "mode"_a = "single", "threads"_a = 1u, "bundle_size"_a = kDefaultBundleSide,
             "Any-hit queries: bool array, True where something lies in [tmin, tmax].")
        .def("last_stats", &last_stats, "Counters and time of the last intersect/occluded call.")
        .def("tree_stats",
             [](const PyScene& s, const std::string& tree) {
                 const TreeKind kind = parse_tree(tree);
                 TreeStats stats;
                 {
                     nb::gil_scoped_release release;
                     stats = s.scene->tree_stats(kind);
                 }
                 return tree_stats_dict(stats);
             },
             "tree"_a = "bvh", "Build record of a tree (builds it if it is not built yet).")
        .def("is_built", [](const PyScene& s, const std::string& tree) { return s.scene->is_built(parse_tree(tree)); },
             "tree"_a);

    nb::class_<RenderJob>(m, "RenderJob", "A tiled render running on native threads.")
        .def("__init__",
             [](RenderJob* self, const PyScene& scene, std::uint32_t width, std::uint32_t height, const nb::dict& camera,
                nb::handle base_colors, nb::handle triangle_material, nb::handle lights, nb::handle world_color,
                nb::handle corner_normals, nb::handle terminator_offset, nb::handle metallic, nb::handle transmission,
                nb::handle ior,
                nb::handle roughness, nb::handle alpha, nb::handle emission, nb::handle textures,
                nb::handle base_color_texture, nb::handle corner_uvs, nb::handle multiscatter,
                nb::handle specular_ior_level, nb::handle specular_tint, nb::handle emission_sampling,
                nb::handle bump_map_correction, nb::handle factor_textures, nb::handle emission_texture,
                nb::handle normal_map,
                nb::handle corner_tangents, nb::handle bump, nb::handle corner_coords, std::uint32_t samples, std::uint32_t seed, unsigned threads,
                std::uint32_t tile_size, bool transparent_background, double time_limit, double noise_threshold,
                const std::string& strategy,
                std::uint32_t max_depth, std::uint32_t ao_samples, float ao_distance, std::uint32_t gi_bounces,
                nb::handle passes, float pass_alpha_threshold, nb::handle region) {
                 // Validate everything first, then construct in place (RenderJob is not movable).
                 RenderJobArgs args = render_job_args(
                     scene, width, height, camera, base_colors,
                     {metallic, transmission, ior, roughness, alpha, emission, multiscatter, specular_ior_level,
                      specular_tint, emission_sampling, bump_map_correction, textures, base_color_texture, corner_uvs,
                      factor_textures, emission_texture, normal_map, corner_tangents, bump, corner_coords},
                     triangle_material, lights, world_color, corner_normals, terminator_offset, samples, seed, threads, tile_size, transparent_background,
                     {time_limit, noise_threshold, strategy, max_depth, ao_samples, ao_distance, gi_bounces}, passes,
                     pass_alpha_threshold, region);
                 new (self) RenderJob(std::move(args.scene), std::move(args.shading), args.camera, args.settings);
             },
             "scene"_a, "width"_a, "height"_a, "camera"_a, "base_colors"_a, "triangle_material"_a,
             "lights"_a, "world_color"_a,
             "corner_normals"_a = nb::none(), "terminator_offset"_a = nb::none(), "metallic"_a = nb::none(), "transmission"_a = nb::none(),
             "ior"_a = nb::none(), "roughness"_a = nb::none(), "alpha"_a = nb::none(), "emission"_a = nb::none(),
             "textures"_a = nb::none(),
             "base_color_texture"_a = nb::none(), "corner_uvs"_a = nb::none(), "multiscatter"_a = nb::none(),
             "specular_ior_level"_a = nb::none(), "specular_tint"_a = nb::none(), "emission_sampling"_a = nb::none(),
             "bump_map_correction"_a = nb::none(), "factor_textures"_a = nb::none(), "emission_texture"_a = nb::none(),
             "normal_map"_a = nb::none(),
             "corner_tangents"_a = nb::none(), "bump"_a = nb::none(), "corner_coords"_a = nb::none(), "samples"_a = 1u, "seed"_a = 0u, "threads"_a = 0u,
             "tile_size"_a = 32u, "transparent_background"_a = false, "time_limit"_a = 0.0,
             "noise_threshold"_a = 0.0, "strategy"_a = "coupled", "max_depth"_a = 1u,
             "ao_samples"_a = 0u, "ao_distance"_a = 10.0f, "gi_bounces"_a = 0u, "passes"_a = nb::tuple(),
             "pass_alpha_threshold"_a = 0.5f, "region"_a = nb::none(),
             "samples is the most per pixel; time_limit (seconds) and noise_threshold (estimated relative RMS "
             "error) stop sooner when > 0. Materials: base_colors (M, 3) and optional per-material metallic, transmission, ior, roughness "
             "(of metal, glass and the specular layer: GGX with alpha = roughness^2), alpha (opacity; the rest passes through), multiscatter "
             "(bools: Cycles' Multiscatter GGX on the rough metal, glass and specular layer lobes; off: single-scatter "
             "GGX), specular_ior_level (Principled Specular IOR Level of the dielectric layer over the base, F0 = "
             "F0(ior) * 2 * level; default 0: no layer; Blender's 0.5) (M,), specular_tint (M, 3), "
             "emission (M, 3) and emission_sampling (bools, default all: emissive triangles sampled as lights, "
             "Cycles' Emission Sampling; off: only rays that hit them see them) (M,), bump_map_correction (bools, default all: "
             "Cycles' Bump Map Correction, the normal of metal, glass and the specular layer turned toward the geometric "
             "normal where its mirror image of the view would leave the surface too low) (M,); textures: a list of {'pixels': (H, W, 3|4) linear float, rows bottom-up, 'extension': "
             "'repeat'|'extend'|'clip'|'mirror', 'interpolation': 'linear'|'closest'|'cubic', 'colorspace': 'linear'|'srgb', "
             "'source': 'uv'|'coordinates' (corner_coords), 'transform': 3 x 4 affine map of that point, 'ops': the colour and math nodes after the image, a list of "
             "{'kind': 'affine', 'matrix', 'offset', 'low', 'high'} | {'kind': 'grey'} | {'kind': 'ramp', 'table', "
             "'interpolate'}}, base_color_texture (M,) indices (-1: none), factor_textures (a dict of (M,) indices keyed 'roughness', "
             "'metallic', 'transmission', 'alpha', 'ior', 'specular_ior_level', 'emission_strength': the texture's luminance, or its grey value, replaces the input at each hit; the strength multiplies emission), "
             "emission_texture (M,) indices (the texture multiplies emission at each hit), normal_map "
             "({'texture': (M,) indices, 'strength': (M,)}: Blender's tangent-space Normal Map node on the Normal input) with "
             "corner_tangents (3T, 6: tangent, bitangent, in world space; both 0: no frame), bump ({'texture': (M,) "
             "indices, 'strength': (M,) >= 0, 'distance': (M,), negative for Invert}: Blender's Bump node on the Normal "
             "input, over the normal map), corner_uvs (3T, 2) and corner_coords (3T, 3: the points textures of source "
             "'coordinates' read, e.g. Blender's Generated or Object). terminator_offset (T,): per triangle, its "
             "object's shadow terminator Geometry Offset in [0, 1] (Cycles' default 0.1; shadow rays near a smooth-shaded "
             "facet's plane start from the round surface its corner_normals describe; default none). lights: None or a dict of per-light arrays (see LIGHT_KEYS): 'type' ('point', 'spot', "
             "'sun', 'area'), 'position' (L, 3) and 'color' (L, 3) in W/sr (point, spot), W/m^2 (sun) or "
             "W/(m^2 sr) (area), and optional 'direction', 'axis_u', 'radius', 'sphere', 'spot_size', 'spot_blend', "
             "'angle', 'size' (L, 2), 'ellipse', 'cast_shadow', and 'diffuse', 'glossy', 'transmission' (bools, default true: "
             "the surfaces it lights, Cycles' ray visibility: the diffuse base, the reflections of metal, glass and the "
             "specular layer, glass's refraction; ideal reflections and refractions see its shape where it lights "
             "them), 'camera' (bools, default false: camera rays see its shape), 'mis' (bools, default true: rough "
             "reflections and refractions see its shape too, weighted against light sampling, Cycles' Multiple "
             "Importance). strategy: 'coupled' (the paper's dispatch), 'bvh' or 'bsp' (one tree for all rays). "
             "passes: the render passes to compute besides Combined, any of 'depth' (along the view axis, 1e10 on the "
             "background), 'normal' (world-space shading normal) and 'ao' (unoccluded fraction within ao_distance); "
             "pass_alpha_threshold: depth and normal come from the first surface of at least this alpha (Cycles' View "
             "Layer Alpha Threshold); region: None or (x, y, w, h), the only pixels traced (a border render).")
        .def("start", &RenderJob::start)
        .def("wait_tiles", &wait_tiles, "timeout"_a = 0.05,
             "Waits up to `timeout` seconds; returns [(x, y, w, h, rgba[h, w, 4], samples, passes), ...]: the tiles a "
             "pass updated since the last call (x, y in the whole image), each with its mean over `samples` samples per "
             "pixel; passes: dict of the passes asked for, 'depth' [h, w, 1], 'normal' [h, w, 3], 'ao' [h, w, 3].")
        .def("cancel", &RenderJob::cancel)
        .def("join", &RenderJob::join, nb::call_guard<nb::gil_scoped_release>())
        .def("stats", &render_stats);
}
