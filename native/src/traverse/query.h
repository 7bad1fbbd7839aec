// What a traversal looks for.
#pragma once

#include "../simd/isa.h"

#include <cstdint>

#include "../core/ray.h"

namespace tandem {
TANDEM_ISA_BEGIN

enum class Query {
    Closest,  // the nearest hit (smallest t, then smallest primitive id)
    Any,      // whether anything lies on [tmin, tmax] (shadow and occlusion rays)
};

// Once a closest hit at t is known, subtrees are still visited up to a little beyond it:
// t + kTieSlack * (t + reach), where reach = |origin|_inf / |dir|_inf. A box entry and a
// triangle's t are rounded differently, so without this slack a triangle hit at (nearly)
// the same distance in another subtree — a shared edge, a coincident duplicate — would be
// found or culled depending on traversal order. With it every mode tests the same
// candidates and the exact (t, primitive id) rule picks the same one. 2^-19 is 16 float
// ulps of max(t, reach): above the few ulps of disagreement, and small enough that a
// scene far from the origin (reach large against its size) is not traversed as if its
// split planes were all ties. 2^-16 made the BSP 50x slower on a sphere of radius 2 at
// 1e5 (tools/robustness.py, watertight case).
constexpr float kTieSlack = 1.0f / 524288.0f;

// The closest-hit rule of every single-ray kernel: a hit at t on triangle `prim` replaces
// the best so far if it is nearer, or equally near on a lower primitive id.
inline bool improves_closest(bool found, const Hit& best, float t, std::uint32_t prim) {
    return !found || t < best.t || (t == best.t && prim < static_cast<std::uint32_t>(best.prim));
}

TANDEM_ISA_END
}  // namespace tandem
