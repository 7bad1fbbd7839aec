// Blender's Normal Map node in tangent space, as Cycles evaluates it (svm_node_normal_map):
// an image's colour c in [0, 1]^3 read as the direction 2c - 1 in the frame of the
// surface's tangent T (MikkTSpace, from the UV map), bitangent B = sign * (N x T) and
// normal N, all three interpolated over the triangle and left unnormalized, as Cycles
// leaves them. Strength s scales the tangential part and moves the normal part toward
// 1: (s x, s y, mix(1, z, clamp(s, 0, 1))), so 0 gives N itself and 1 the map.
//
// Cycles mixes in the object's frame and turns the result by the inverse transpose of the
// object's transform; that is linear, so mixing the turned T, B and N gives the same
// direction. The export hands over T and B turned so, per corner, and divided by the
// length of the turned N, whose unit vector the corner normals are: the mix is then Cycles'
// direction at the corners for any transform, stretched ones included.
#pragma once

#include <algorithm>
#include <cmath>

#include "../core/vec.h"
#include "microfacet.h"

namespace tandem {

// The mapped normal (unit length) in the mesh's own orientation; `normal` (normalized)
// where the frame gives no direction (a zero or non-finite result).
inline Vec3f tangent_space_normal(const Vec3f& color, float strength, const Vec3f& tangent, const Vec3f& bitangent,
                                  const Vec3f& normal) {
    const Vec3f c = (color - Vec3f(0.5f)) * 2.0f;
    const float normal_part = 1.0f + (c.z - 1.0f) * std::clamp(strength, 0.0f, 1.0f);
    const Vec3f mapped = tangent * (c.x * strength) + bitangent * (c.y * strength) + normal * normal_part;
    const float length2 = dot(mapped, mapped);
    if (!(length2 > 0.0f) || !std::isfinite(length2)) return normalize(normal);
    return mapped * (1.0f / std::sqrt(length2));
}

// The light a diffuse lobe with a mapped normal `n` takes from unit direction `dir`, as a
// factor, where `smooth` is the surface's own (interpolated) normal (Cycles'
// bump_shadowing_term, after Conty Estevez, Lecocq and Stein, "A Microfacet-Based Shadowing
// Function to Solve the Bump Terminator Problem"). A direction that the map and the smooth
// surface put on different sides gets none, so no light leaks through opaque geometry;
// with Bump Map Correction (`soften`) the rest fades toward the smooth surface's horizon
// by GGX's shadowing of a microsurface as rough as the map tilts the normal, so that bumps
// do not light up past the terminator.
inline float bump_shadowing(const Vec3f& smooth, const Vec3f& n, const Vec3f& dir, bool soften) {
    if (n == smooth) return 1.0f;
    const float cos_si = dot(smooth, dir), cos_sn = dot(smooth, n);
    if (cos_si * cos_sn * dot(n, dir) < 0.0f) return 0.0f;
    if (!soften) return 1.0f;
    const float cos_i = std::fabs(cos_si), cos_d = std::fabs(cos_sn);
    if (cos_d >= 1.0f || cos_i >= 1.0f) return 1.0f;
    // Cycles' cut-off: a direction in the smooth surface's plane takes nothing.
    constexpr float kGrazingCos = 1e-6f;
    if (cos_i < kGrazingCos) return 0.0f;
    // The microsurface's roughness from the tilt: alpha^2 = tan^2(tilt) / 8, at most 1.
    const float tan2_d = 1.0f / (cos_d * cos_d) - 1.0f;
    const float alpha2 = std::clamp(0.125f * tan2_d, 0.0f, 1.0f);
    return 1.0f / (1.0f + ggx_lambda(alpha2, cos_i));
}

}  // namespace tandem
