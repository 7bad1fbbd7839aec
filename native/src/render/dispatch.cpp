#include "dispatch.h"

#include <stdexcept>
#include <string>

#include "../core/cpu_clock.h"
#include "../core/enum_names.h"

namespace tandem {

const char* ray_type_name(RayType type) {
    switch (type) {
        case RayType::Primary: return "primary";
        case RayType::Shadow: return "shadow";
        case RayType::Secondary: return "secondary";
        case RayType::AmbientOcclusion: return "ao";
        case RayType::DiffuseBounce: return "gi";
    }
    return "?";
}

Strategy parse_strategy(const std::string& name) {
    if (const auto strategy = enum_from_name<Strategy>(name, kStrategyCount, strategy_name)) return *strategy;
    throw std::invalid_argument("strategy must be " + quoted_enum_names<Strategy>(kStrategyCount, strategy_name, " or ") +
                                ", got '" + name + "'");
}

const char* strategy_name(Strategy strategy) {
    switch (strategy) {
        case Strategy::Coupled: return "coupled";
        case Strategy::Bsp: return "bsp";
        case Strategy::Bvh: return "bvh";
    }
    return "?";
}

// The `bsp` and `bvh` strategies are the paper's one-tree scenarios: 8x8 bundles where the
// rays come in coherent bundles, 2x2 packets otherwise. `coupled` picks per ray type the
// tree and packet that measured fastest for the SIMD width at hand (README, "Wide
// packets"). With 4 lanes (SSE4.2) that is the paper's Fig. 5: bundles on the BVH, all
// other rays as 2x2 packets on the BSP. With 8 lanes (AVX2) the BVH's 8-ray packets beat
// the BSP's 2x2 ones on every incoherent ray type, while 8x8 bundles stay ahead on the
// coherent ones. With 16 lanes (AVX-512) the BVH's 16-ray packets beat both, for every
// ray type, so a coupled render there never builds the BSP.
TraceRoute route(Strategy strategy, RayType type, bool coherent, int wide_width) {
    // Primary rays always come in bundles; AO and GI rays never do.
    const bool bundled = type == RayType::Primary ||
                         (coherent && (type == RayType::Shadow || type == RayType::Secondary));
    const TraceMode mode = bundled ? TraceMode::Bundle : TraceMode::Simd;
    constexpr int kWideBeatsBsp = 8;      // lanes from which wide BVH packets beat the BSP's 2x2 ones
    constexpr int kWideBeatsBundles = 16;  // lanes from which they beat 8x8 bundles too
    switch (strategy) {
        case Strategy::Bsp: return {TreeKind::Bsp, mode};
        case Strategy::Bvh: return {TreeKind::Bvh, mode};
        case Strategy::Coupled:
            if (wide_width >= kWideBeatsBundles || (wide_width >= kWideBeatsBsp && !bundled)) {
                return {TreeKind::Bvh, TraceMode::Wide};
            }
            return {bundled ? TreeKind::Bvh : TreeKind::Bsp, mode};
    }
    return {TreeKind::Bvh, mode};
}

std::uint64_t RayTypeCounts::total_rays() const {
    std::uint64_t n = 0;
    for (const auto& per_tree : rays) {
        for (const std::uint64_t r : per_tree) n += r;
    }
    return n;
}

double RayTypeCounts::total_seconds() const {
    double s = 0.0;
    for (const auto& per_tree : seconds) {
        for (const double t : per_tree) s += t;
    }
    return s;
}

RayTypeCounts& RayTypeCounts::operator+=(const RayTypeCounts& o) {
    for (std::size_t t = 0; t < kTreeCount; ++t) {
        for (std::size_t m = 0; m < kModeCount; ++m) {
            rays[t][m] += o.rays[t][m];
            seconds[t][m] += o.seconds[t][m];
        }
    }
    return *this;
}

std::uint64_t RayCounts::total_rays() const {
    std::uint64_t n = 0;
    for (const RayTypeCounts& t : types) n += t.total_rays();
    return n;
}

RayCounts& RayCounts::operator+=(const RayCounts& o) {
    for (std::size_t i = 0; i < kRayTypeCount; ++i) types[i] += o.types[i];
    trace += o.trace;
    return *this;
}

void RayDispatcher::ensure_tree(TreeKind tree) const {
    if (tree == TreeKind::Bvh) {
        scene_.bvh(cancel_);
    } else {
        scene_.kd_tree(cancel_);
    }
}

// Traces `rays` in at most two calls, one per route, in the caller's order within each.
// `trace(route, rays, results)` does the tracing of one contiguous batch.
template <class Result, class TraceFn>
void RayDispatcher::split_by_route(RayType type, std::span<const Ray> rays, std::span<const std::uint8_t> coherent,
                                   std::span<Result> results, std::vector<Result>& gathered_results,
                                   RayCounts& counts, TraceFn&& trace) {
    if (rays.empty()) return;
    const TraceRoute routes[2] = {route(strategy_, type, false, wide_width_), route(strategy_, type, true, wide_width_)};
    std::size_t coherent_count = 0;
    for (const std::uint8_t c : coherent) coherent_count += c != 0;
    RayTypeCounts& type_counts = counts.of(type);

    auto timed_trace = [&](const TraceRoute& r, std::span<const Ray> batch, std::span<Result> out) {
        ensure_tree(r.tree);  // a lazy build is not trace time
        const double t0 = thread_cpu_seconds();
        trace(r, batch, out);
        const double dt = thread_cpu_seconds() - t0;
        const auto tree = static_cast<std::size_t>(r.tree);
        const auto mode = static_cast<std::size_t>(r.mode);
        type_counts.rays[tree][mode] += batch.size();
        type_counts.seconds[tree][mode] += dt;
    };

    const bool one_route = coherent_count == 0 || coherent_count == rays.size() ||
                           (routes[0].tree == routes[1].tree && routes[0].mode == routes[1].mode);
    if (one_route) {
        timed_trace(routes[coherent_count == rays.size() ? 1 : 0], rays, results);
        return;
    }
    // Coherent rays first (BVH work of the tile before BSP work, §4.2), then the rest.
    for (const int pass : {1, 0}) {
        gathered_rays_.clear();
        gathered_index_.clear();
        for (std::size_t i = 0; i < rays.size(); ++i) {
            if ((coherent[i] != 0) == (pass == 1)) {
                gathered_rays_.push_back(rays[i]);
                gathered_index_.push_back(static_cast<std::uint32_t>(i));
            }
        }
        gathered_results.resize(gathered_rays_.size());
        timed_trace(routes[pass], gathered_rays_, gathered_results);
        for (std::size_t k = 0; k < gathered_index_.size(); ++k) results[gathered_index_[k]] = gathered_results[k];
    }
}

void RayDispatcher::intersect(RayType type, std::span<const Ray> rays, std::span<const std::uint8_t> coherent,
                              std::span<Hit> hits, RayCounts& counts) {
    split_by_route(type, rays, coherent, hits, gathered_hits_, counts,
                   [&](const TraceRoute& r, std::span<const Ray> batch, std::span<Hit> out) {
                       scene_.intersect(batch, out, r.tree, r.mode, 1, counts.trace);
                   });
}

void RayDispatcher::occluded(RayType type, std::span<const Ray> rays, std::span<const std::uint8_t> coherent,
                             std::span<std::uint8_t> blocked, RayCounts& counts) {
    split_by_route(type, rays, coherent, blocked, gathered_blocked_, counts,
                   [&](const TraceRoute& r, std::span<const Ray> batch, std::span<std::uint8_t> out) {
                       scene_.occluded(batch, out, r.tree, r.mode, 1, counts.trace);
                   });
}

}  // namespace tandem
