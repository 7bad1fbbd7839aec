// The triangle that last blocked a lane of an any-hit packet, which a thread's next packet
// tests before it walks the tree (Haines & Greenberg's shadow cache, 1986): neighbouring
// shadow and AO rays are often blocked by the same wall. A hit on it is a hit of the ray,
// which is all an any-hit search answers, so the cache changes the work, never an answer.
// Each tree's packet kernels keep their own (the index is into that tree's triangle
// array), one per run of packets on a thread.
#pragma once

#include <cstdint>

namespace tandem {

struct BlockerCache {
    static constexpr std::uint32_t kNone = ~0u;
    std::uint32_t tri = kNone;  // an index into the tree's triangles (Bvh::tris, KdTree::tris)
};

}  // namespace tandem
