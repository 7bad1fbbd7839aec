// Before anything is traced: which ray types this scene and these settings can produce,
// hence which trees the strategy may need, and what is left out and why. The trees
// themselves are still built lazily, on the first batch routed to them, so a tree a
// possible ray type would use is built only if such rays actually occur.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "dispatch.h"
#include "settings.h"
#include "shading.h"

namespace tandem {

struct RenderPlan {
    std::array<bool, kRayTypeCount> traces{};  // per RayType: can this render produce it?
    std::array<bool, kTreeCount> may_use{};    // per TreeKind: does a possible ray type route to it?
    TreeKind primary_tree = TreeKind::Bvh;      // built before the workers start
    int wide_width = 4;                         // the wide packets the routes were chosen for
    bool shading_ao = false;  // AO rays light diffuse points (the AO pass may trace AO rays without it)
    // Rays go on through alpha surfaces (a material has alpha below 1): camera, secondary
    // and GI rays as pass-through children; and, if there are any, shadow and AO rays
    // (transparent shadows: the AO rays stand for the world's light).
    bool pass_through = false;
    bool transparent_shadows = false;
    // Some rough metal or specular layer (metal table) or rough glass (glass table) has
    // Multiscatter GGX: its albedo table (ggx_albedo.h) is needed.
    bool metal_albedo_table = false;
    bool glass_albedo_table = false;
    // Some diffuse base lies under a specular layer: the layer's table is needed.
    bool specular_layer_table = false;
    // Some surface emits and some diffuse or rough point can be lit: emissive triangles
    // are sampled as lights (emitters.h).
    bool emitter_sampling = false;
    // Some light has a shape that camera rays or ideal reflections and refractions may see.
    bool lights_seen = false;
    std::vector<std::string> left_out;         // what is skipped, in words

    bool has(RayType type) const { return traces[static_cast<std::size_t>(type)]; }
};

RenderPlan plan_render(const ShadingInputs& shading, const RenderSettings& settings);

}  // namespace tandem
