#include "render_plan.h"

#include "../scene/trace_kernels.h"

namespace tandem {

RenderPlan plan_render(const ShadingInputs& shading, const RenderSettings& settings) {
    RenderPlan plan;
    std::vector<bool> used(shading.materials.size(), false);
    for (const std::uint32_t m : shading.triangle_material) used[m] = true;
    // What the used materials need: diffuse points (lit, AO, GI), specular children,
    // rough points (lit), pass-throughs and transparent shadows.
    bool diffuse = false, specular = false, rough = false, transparent = false, emissive = false;
    bool multiscatter_metal = false, multiscatter_glass = false, layered_diffuse = false;
    for (std::size_t m = 0; m < used.size(); ++m) {
        if (!used[m]) continue;
        // With factor textures, whether some hit on the material has the property.
        const Material& material = shading.materials[m];
        const auto somewhere = [&](auto&& property) { return shading.holds_somewhere(material, property); };
        diffuse = diffuse || somewhere([](const Material& x) { return x.is_diffuse(); });
        specular = specular || somewhere([](const Material& x) { return x.is_specular(); });
        rough = rough || somewhere([](const Material& x) { return x.is_rough(); });
        transparent = transparent || somewhere([](const Material& x) { return x.is_transparent(); });
        emissive = emissive || somewhere([](const Material& x) { return x.is_sampled_emitter(); });
        multiscatter_metal = multiscatter_metal || somewhere([](const Material& x) {
                                 return x.is_multiscatter_metal() || x.is_multiscatter_specular_layer();
                             });
        layered_diffuse = layered_diffuse || somewhere([](const Material& x) { return x.is_layered_diffuse(); });
        multiscatter_glass = multiscatter_glass || somewhere([](const Material& x) { return x.is_multiscatter_glass(); });
    }
    bool shadowed_light = false;
    for (const Light& light : shading.lights) shadowed_light = shadowed_light || light.cast_shadow;

    auto set = [&](RayType type, bool on) { plan.traces[static_cast<std::size_t>(type)] = on; };
    set(RayType::Primary, true);
    plan.emitter_sampling = emissive && (diffuse || rough);
    set(RayType::Shadow, (diffuse || rough) && (shadowed_light || plan.emitter_sampling));
    // Pass-through rays are secondary rays too, whatever the max depth (which bounds
    // reflection and refraction only).
    set(RayType::Secondary, (specular && settings.max_depth > 0) || transparent);
    plan.pass_through = transparent;
    plan.shading_ao = diffuse && settings.ao_samples > 0;
    // The AO pass traces AO rays from every camera hit, whatever its material.
    set(RayType::AmbientOcclusion, plan.shading_ao || settings.passes.ao);
    set(RayType::DiffuseBounce, diffuse && settings.gi_bounces > 0);
    const bool occlusion_rays = plan.has(RayType::Shadow) || plan.has(RayType::AmbientOcclusion);
    plan.transparent_shadows = transparent && occlusion_rays;

    bool shaped_light = false, camera_sees_light = false;
    for (const Light& light : shading.lights) {
        shaped_light = shaped_light || light.has_shape();
        camera_sees_light = camera_sees_light || (light.has_shape() && light.seen_by_camera);
    }
    plan.lights_seen = camera_sees_light || (shaped_light && specular && settings.max_depth > 0);

    plan.metal_albedo_table = multiscatter_metal;
    plan.glass_albedo_table = multiscatter_glass;
    plan.specular_layer_table = layered_diffuse;

    auto& out = plan.left_out;
    if (!plan.has(RayType::Shadow)) {
        if (!diffuse && !rough) {
            out.push_back("shadow rays: no diffuse or rough surface to light");
        } else if (shading.lights.empty()) {
            out.push_back("shadow rays: the scene has no lights and no emissive surface");
        } else {
            out.push_back("shadow rays: no light casts shadows and no surface emits");
        }
    }
    if (!plan.lights_seen) {
        out.push_back(shaped_light ? "light shapes: no camera ray or ideal reflection or refraction may see them"
                                   : "light shapes: no light has a size");
    }
    if (!plan.emitter_sampling) {
        out.push_back(emissive ? "emitter sampling: no diffuse or rough surface to light"
                               : "emitter sampling: no emissive surface sampled as a light");
    }
    if (occlusion_rays && !plan.transparent_shadows) {
        out.push_back("transparent shadows: no material has alpha below 1");
    }
    if (!multiscatter_metal) {
        out.push_back("metal albedo table: no rough metal or specular layer with Multiscatter GGX");
    }
    if (!multiscatter_glass) out.push_back("glass albedo table: no rough glass with Multiscatter GGX");
    if (!layered_diffuse) out.push_back("specular layer table: no diffuse base under a specular layer");
    if (!plan.has(RayType::Secondary)) {
        if (!specular) {
            out.push_back("secondary rays: no reflective, transmissive or transparent material");
        } else {
            out.push_back("secondary rays: max depth is 0 and no material is transparent");
        }
    }
    if (!plan.has(RayType::AmbientOcclusion)) {
        if (settings.ao_samples == 0) {
            out.push_back("AO rays: ambient occlusion is off and so is the AO pass");
        } else {
            out.push_back("AO rays: no diffuse surface, and the AO pass is off");
        }
    }
    if (settings.gi_bounces == 0) {
        out.push_back("GI rays: diffuse bounces are off");
    } else if (!diffuse) {
        out.push_back("GI rays: no diffuse surface");
    }

    if (!settings.passes.depth) out.push_back("depth pass: off");
    if (!settings.passes.normal) out.push_back("normal pass: off");
    if (!settings.passes.ao) out.push_back("AO pass: off (no AO rays are traced for it)");

    // The routes depend on the SIMD width of the kernels in use; the dispatcher takes the
    // same width from the plan, so the trees planned are the trees used.
    plan.wide_width = active_trace_kernels().wide_packet_width;
    plan.primary_tree = route(settings.strategy, RayType::Primary, true, plan.wide_width).tree;
    // Shading points are coherent when their ray was (camera rays, coherent secondary
    // bundles); only secondary and GI rays make incoherent ones.
    const bool incoherent_points = plan.has(RayType::Secondary) || plan.has(RayType::DiffuseBounce);
    auto may_route = [&](RayType type, bool coherent) {
        if (!plan.has(type)) return;
        plan.may_use[static_cast<std::size_t>(route(settings.strategy, type, coherent, plan.wide_width).tree)] = true;
    };
    may_route(RayType::Primary, true);
    may_route(RayType::Shadow, true);
    // Shadow rays followed through alpha surfaces are traced as incoherent batches.
    if (incoherent_points || plan.transparent_shadows) may_route(RayType::Shadow, false);
    may_route(RayType::Secondary, true);
    may_route(RayType::Secondary, false);
    may_route(RayType::AmbientOcclusion, false);
    may_route(RayType::DiffuseBounce, false);
    for (const TreeKind tree : {TreeKind::Bvh, TreeKind::Bsp}) {
        if (!plan.may_use[static_cast<std::size_t>(tree)]) {
            out.push_back(std::string(tree_name(tree)) + " tree: no ray type of this render uses it with strategy '" +
                          strategy_name(settings.strategy) + "'");
        }
    }
    return plan;
}

}  // namespace tandem
