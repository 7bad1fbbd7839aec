// The shadow terminator of smooth-shaded meshes, as Cycles treats it (Object > Shading >
// Shadow Terminator > Geometry Offset, 0.1 by default there; after Hanika, "Hacking the
// Shadow Terminator", Ray Tracing Gems II, 2021). A coarse mesh with interpolated normals
// is shaded as if it were round, but its shadow rays leave the flat facets: just before the
// terminator a light lies above the round surface the normals describe yet below the
// neighbouring facet, so the shading says lit and the shadow ray says hidden, and the
// shadow's edge follows the facets. Shadow rays that leave close to the facet's plane start
// instead from the point lifted toward that round surface.
#pragma once

#include <algorithm>
#include <cmath>

#include "../core/ray.h"
#include "../core/vec.h"

namespace tandem {

// The lift of the point at barycentrics (w1, w2) of triangle `v` with corner normals `n`
// (unit, unflipped) onto the round surface they describe, along their interpolated normal
// (not normalised, as Cycles takes it). `facing` is the geometric normal on the side the
// shadow ray leaves. The height is a parabola through the corners' tangent planes (its
// coefficients: how the normals turn along each edge), kept at least half of it and, on the
// side the normals face, no lower than where the corners' tangent planes still lie above
// the point (their lowest envelope, which keeps a concave spot flat).
inline Vec3f smooth_surface_lift(const Vec3f (&v)[3], const Vec3f (&n)[3], float w1, float w2, const Vec3f& facing) {
    const float w0 = 1.0f - w1 - w2;
    const Vec3f p = v[0] * w0 + v[1] * w1 + v[2] * w2;
    const Vec3f normal = n[0] * w0 + n[1] * w1 + n[2] * w2;
    const float a = dot(n[2] - n[0], v[0] - v[2]);
    const float b = dot(n[2] - n[1], v[1] - v[2]);
    const float c = dot(n[1] - n[0], v[1] - v[0]);
    const float parabola = a * w0 * (w0 - 1.0f) + (a + b + c) * w0 * w1 + b * w1 * (w1 - 1.0f);
    // Per corner k: how far its tangent plane lies above (below, on the other side) the point,
    // raised by how far the other corners reach past it along its normal.
    const bool above = dot(normal, facing) > 0.0f;
    const float side = above ? 1.0f : -1.0f;
    float envelope = kInfinity;
    for (int k = 0; k < 3; ++k) {
        const Vec3f& i = v[(k + 1) % 3];
        const Vec3f& j = v[(k + 2) % 3];
        const float reach = std::max(std::max(dot(i - v[k], n[k]) * side, dot(j - v[k], n[k]) * side), 0.0f);
        envelope = std::min(envelope, std::max(dot(v[k] - p, n[k]) * side + reach, 0.0f));
    }
    const float height = above ? std::max(envelope, 0.5f * parabola) : std::min(-envelope, 0.5f * parabola);
    return normal * height;
}

// How much of the lift a shadow ray toward unit direction `l` takes, from a point whose
// interpolated normal `ns` and geometric normal `ng` face the side it leaves: all of it well
// below `cutoff` (the object's Geometry Offset), fading to none above, where a ray leaves
// far enough from the facet's plane not to meet the neighbouring facets.
inline float terminator_lift_amount(float cutoff, const Vec3f& ns, const Vec3f& ng, const Vec3f& l) {
    if (!(cutoff > 0.0f)) return 0.0f;
    const float ns_l = std::fabs(dot(ns, l)), ng_l = dot(ng, l);
    const float amount = ns_l < cutoff ? 2.0f - (ng_l + ns_l) / cutoff : 1.0f - ng_l / cutoff;
    return std::clamp(amount, 0.0f, 1.0f);
}

}  // namespace tandem
