// Counters reported by the traversal kernels and by the tree builders.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace tandem {

// Work done by one trace call. Kernels count into a local copy and merge once per batch,
// so threads never share a hot counter.
struct TraceStats {
    std::uint64_t rays = 0;        // valid rays traversed
    // Ray/box slab tests: one per box a single ray, a packet or a bundle frustum tests.
    std::uint64_t box_tests = 0;
    // Ray/triangle tests: one per ray and triangle tested (a packet test counts its 4 lanes).
    std::uint64_t tri_tests = 0;
    std::uint64_t frustum_tests = 0;     // bundle frustum vs node box or triangle bounds
    std::uint64_t bundles = 0;           // bundles traced
    std::uint64_t bundle_fallbacks = 0;  // bundles without a valid frustum, traced as packets

    TraceStats& operator+=(const TraceStats& o) {
        rays += o.rays;
        box_tests += o.box_tests;
        tri_tests += o.tri_tests;
        frustum_tests += o.frustum_tests;
        bundles += o.bundles;
        bundle_fallbacks += o.bundle_fallbacks;
        return *this;
    }
};

// What a tree build produced: the fields of the benchmark's "build" record.
struct TreeStats {
    std::string tree;
    double seconds = 0.0;
    unsigned build_threads = 1;  // threads the build ran on
    std::uint64_t parallel_subtrees = 0;  // subtrees built apart from the serial top (kd-tree)
    std::uint64_t bytes = 0;
    std::uint64_t nodes = 0;
    std::uint64_t leaves = 0;
    std::uint64_t tri_refs = 0;
    std::uint32_t max_depth = 0;
    double mean_leaf_depth = 0.0;
    double mean_tris_per_leaf = 0.0;
    // Expected cost of a random ray through the tree under the builder's SAH model, in
    // triangle tests (surface areas relative to the root's); only for trees that report it.
    std::optional<double> sah_cost;
};

}  // namespace tandem
