#include "shading.h"

namespace tandem {

Material ShadingInputs::material_at(const Material& m, std::uint32_t prim, float u, float v) const {
    return with_factors(
        m, [&](std::int32_t texture) { return textures[static_cast<std::size_t>(texture)].to_scalar(texture_value(texture, prim, u, v)); },
        [&](std::int32_t texture) { return texture_value(texture, prim, u, v); });
}

Vec3f ShadingInputs::perturbed_normal(const Material& m, std::uint32_t prim, float u, float v, const Vec3f& facing,
                                      bool backfacing) const {
    const Vec3f n = m.normal_map_texture >= 0 && !corner_tangents.empty()
                        ? mapped_normal(m, prim, u, v, facing, backfacing)
                        : shading_normal(prim, u, v, facing);
    if (m.bump_texture < 0 || surface_du.empty()) return n;
    // On a back face the bump acts on the front's normal and its result is negated, as the
    // normal map's (Cycles negates dPdu and dPdv there, so its heights' differences, taken
    // along them, change sign with the normal: the bump seen from behind).
    if (!backfacing) return bumped_normal(m, prim, u, v, n);
    return -bumped_normal(m, prim, u, v, -n);
}

// Cycles' Bump node (svm_node_set_bump): with Rx = dPdy x N, Ry = N x dPdx and det =
// dPdx . Rx, the normal |det| N - distance sign(det) (h_x Rx + h_y Ry), where h_x and h_y
// are the height's changes along the surface differentials dPdx and dPdy. Cycles takes
// those from the ray's footprint; the result is the same for any two directions in the
// triangle's plane (both terms change by the same determinant), so Tandem takes the
// triangle's edges, the derivatives of its points along its barycentric coordinates, and
// the heights' derivatives along the same: the limit Cycles' finite differences, a tenth
// of a pixel apart, approach, whatever the texture reads (UVs or corner coordinates).
Vec3f ShadingInputs::bumped_normal(const Material& m, std::uint32_t prim, float u, float v,
                                   const Vec3f& normal) const {
    const Texture& height = textures[static_cast<std::size_t>(m.bump_texture)];
    const TexturePoint c0 = texture_point(height, prim, 0.0, 0.0);
    const TexturePoint c1 = texture_point(height, prim, 1.0, 0.0);
    const TexturePoint c2 = texture_point(height, prim, 0.0, 1.0);
    const double step = height.derivative_step({c1.x - c0.x, c1.y - c0.y, c1.z - c0.z},
                                               {c2.x - c0.x, c2.y - c0.y, c2.z - c0.z});
    if (!(step > 0.0)) return normal;  // the heights do not change across the triangle
    const double at = height.scalar(texture_point(height, prim, u, v));
    const auto h_u = static_cast<float>((height.scalar(texture_point(height, prim, u + step, v)) - at) / step);
    const auto h_v = static_cast<float>((height.scalar(texture_point(height, prim, u, v + step)) - at) / step);
    const Vec3f& du = surface_du[prim];
    const Vec3f& dv = surface_dv[prim];
    const Vec3f rx = cross(dv, normal);
    const Vec3f ry = cross(normal, du);
    const float det = dot(du, rx);
    const float sign = det < 0.0f ? -1.0f : 1.0f;
    const Vec3f tilted = normal * std::fabs(det) - (rx * h_u + ry * h_v) * (m.bump_distance * sign);
    const float length2 = dot(tilted, tilted);
    if (!(length2 > 0.0f) || !std::isfinite(length2)) return normal;
    const Vec3f out = tilted * (1.0f / std::sqrt(length2));
    const Vec3f mixed = normalize(out * m.bump_strength + normal * (1.0f - m.bump_strength));
    return all_finite(mixed) && dot(mixed, mixed) > 0.0f ? mixed : normal;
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
    const Vec3f color = texture_value(m.normal_map_texture, prim, u, v);
    const Vec3f n = tangent_space_normal(color, m.normal_map_strength, tangent, bitangent, normal);
    if (!all_finite(n) || dot(n, n) == 0.0f) return shading_normal(prim, u, v, facing);
    return backfacing ? -n : n;
}

}  // namespace tandem
