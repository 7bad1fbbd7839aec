// Blender's Normal Map node in tangent space, as Cycles evaluates it (svm_node_normal_map):
// an image's colour c in [0, 1]^3 read as the direction 2c - 1 in the frame of the
// surface's tangent T (MikkTSpace, from the UV map), bitangent B = sign * (N x T) and
// normal N, all three interpolated over the triangle and left unnormalized, as Cycles
// leaves them. Strength s scales the tangential part and moves the normal part toward
// 1: (s x, s y, mix(1, z, clamp(s, 0, 1))), so 0 gives N itself and 1 the map.
#pragma once

#include <algorithm>
#include <cmath>

#include "../core/vec.h"

namespace tandem {

// The mapped normal (unit length) in the mesh's own orientation; `normal` (normalized)
// where the frame gives no direction (a zero or non-finite result).
inline Vec3f tangent_space_normal(const Vec3f& color, float strength, const Vec3f& tangent, float sign,
                                  const Vec3f& normal) {
    const Vec3f c = (color - Vec3f(0.5f)) * 2.0f;
    const float normal_part = 1.0f + (c.z - 1.0f) * std::clamp(strength, 0.0f, 1.0f);
    const Vec3f bitangent = cross(normal, tangent) * sign;
    const Vec3f mapped = tangent * (c.x * strength) + bitangent * (c.y * strength) + normal * normal_part;
    const float length2 = dot(mapped, mapped);
    if (!(length2 > 0.0f) || !std::isfinite(length2)) return normalize(normal);
    return mapped * (1.0f / std::sqrt(length2));
}

}  // namespace tandem
