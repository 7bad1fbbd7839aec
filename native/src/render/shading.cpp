#include "shading.h"

namespace tandem {

Material ShadingInputs::material_at(const Material& m, std::uint32_t prim, float u, float v) const {
    float tu, tv;
    texture_uv(prim, u, v, tu, tv);
    return with_factors(
        m, [&](std::int32_t texture) { return textures[static_cast<std::size_t>(texture)].scalar(tu, tv); },
        [&](std::int32_t texture) { return textures[static_cast<std::size_t>(texture)].sample(tu, tv); });
}

Vec3f ShadingInputs::mapped_normal(const Material& m, std::uint32_t prim, float u, float v, const Vec3f& facing,
                                   bool backfacing) const {
    const std::size_t i = 3 * static_cast<std::size_t>(prim);
    const float w = 1.0f - u - v;
    // As Cycles: the unnormalized interpolations, in the triangle's own orientation.
    const Vec3f tangent = corner_tangents[i] * w + corner_tangents[i + 1] * u + corner_tangents[i + 2] * v;
    const Vec3f bitangent = corner_bitangents[i] * w + corner_bitangents[i + 1] * u + corner_bitangents[i + 2] * v;
    const Vec3f zero(0.0f);
    if (tangent == zero && bitangent == zero) return shading_normal(prim, u, v, facing);
    const Vec3f outward = backfacing ? -facing : facing;
    const Vec3f normal = corner_normals.empty()
                             ? outward
                             : corner_normals[i] * w + corner_normals[i + 1] * u + corner_normals[i + 2] * v;
    float tu, tv;
    texture_uv(prim, u, v, tu, tv);
    const Vec3f color = textures[static_cast<std::size_t>(m.normal_map_texture)].sample(tu, tv);
    const Vec3f n = tangent_space_normal(color, m.normal_map_strength, tangent, bitangent, normal);
    if (!all_finite(n) || dot(n, n) == 0.0f) return shading_normal(prim, u, v, facing);
    return backfacing ? -n : n;
}

}  // namespace tandem
