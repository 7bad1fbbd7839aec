#include "emitters.h"

#include <algorithm>
#include <cmath>

namespace tandem {

EmitterTable::EmitterTable(const Scene& scene, const ShadingInputs& shading) {
    std::vector<std::uint8_t> emissive(shading.materials.size(), 0);
    bool any = false;
    for (std::size_t m = 0; m < emissive.size(); ++m) {
        const Material& material = shading.materials[m];
        emissive[m] = shading.holds_somewhere(material, [](const Material& x) { return x.is_sampled_emitter(); });
        any = any || emissive[m];
        if (emissive[m] && (material.alpha_texture >= 0 || material.emission_texture >= 0 ||
                            material.emission_strength_texture >= 0)) {
            shading_ = &shading;
        }
    }
    if (!any) return;
    double total = 0.0;
    for (std::size_t prim = 0; prim < shading.triangle_material.size(); ++prim) {
        const std::uint32_t m = shading.triangle_material[prim];
        if (!emissive[m]) continue;
        const auto p = static_cast<std::uint32_t>(prim);
        const float area = 0.5f * length(scene.geometric_normal(p));
        const Material& material = shading.materials[m];
        const Vec3f radiance = shading.emitted_high(material);
        // Power up to a constant (pi, and the two sides): area times the mean channel.
        const double power = static_cast<double>(area) * (radiance.x + radiance.y + radiance.z) / 3.0;
        if (!(power > 0.0) || !std::isfinite(power)) continue;  // no area, or an area past float
        total += power;
        triangles_.push_back(p);
        cumulative_.push_back(total);
        radiance_.push_back(radiance);
        if (shading_ != nullptr) material_.push_back(m);
        area_density_.push_back(power / area);  // divided by the total below
    }
    for (double& density : area_density_) density /= total;
}

bool EmitterTable::sample(const Scene& scene, const Vec3f& origin, double pick, float u1, float u2,
                          EmitterSample& out) const {
    if (triangles_.empty()) return false;
    // The first triangle whose cumulative power exceeds pick * total.
    const auto found = std::upper_bound(cumulative_.begin(), cumulative_.end(), pick * cumulative_.back());
    const std::size_t i = std::min<std::size_t>(static_cast<std::size_t>(found - cumulative_.begin()), size() - 1);
    // Uniform on the triangle: barycentrics (1 - r, r (1 - u2), r u2) with r = sqrt(u1).
    const float r = std::sqrt(u1);
    const std::uint32_t prim = triangles_[i];
    const Vec3f point = scene.surface_point(prim, r * (1.0f - u2), r * u2);
    const Vec3f to = point - origin;
    const float d2 = dot(to, to);
    const Vec3f n = scene.geometric_normal(prim);
    const float n_length = length(n);
    if (!(d2 > 0.0f) || !(n_length > 0.0f)) return false;
    // Both sides emit: the cosine at the emitter is taken unsigned.
    const float cos_e = std::fabs(dot(n, to)) / (n_length * std::sqrt(d2));
    if (!(cos_e > 0.0f)) return false;
    out.to_emitter = to;
    out.radiance = radiance_[i];
    if (shading_ != nullptr) {
        const Material& m = shading_->materials[material_[i]];
        if (m.has_factor_textures()) out.radiance = shading_->material_at(m, prim, r * (1.0f - u2), r * u2).emitted();
    }
    out.inverse_density = static_cast<float>(cos_e / (d2 * area_density_[i]));
    return std::isfinite(out.inverse_density);
}

float EmitterTable::density(const Scene& scene, std::uint32_t prim, const Ray& ray, float t) const {
    const auto found = std::lower_bound(triangles_.begin(), triangles_.end(), prim);
    if (found == triangles_.end() || *found != prim) return 0.0f;
    const double area_density = area_density_[static_cast<std::size_t>(found - triangles_.begin())];
    // Per area to per solid angle: times distance^2 / cos at the emitter.
    const Vec3f n = scene.geometric_normal(prim);
    const double along = static_cast<double>(t) * length(ray.dir);
    const double cos_e = std::fabs(dot(n, ray.dir)) / (static_cast<double>(length(n)) * length(ray.dir));
    if (!(cos_e > 0.0)) return 0.0f;
    return static_cast<float>(area_density * along * along / cos_e);
}

}  // namespace tandem
