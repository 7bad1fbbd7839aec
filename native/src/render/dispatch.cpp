#include "dispatch.h"

#include <algorithm>
#include <array>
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

namespace {

// Incoherent rays (AO, GI, and shadow and secondary rays from scattered points) reach the
// dispatcher in the order they were made: a 16-ray packet of AO rays holds 4 rays of each
// of 4 points, in all directions. Packet kernels cull a node for a packet only when every
// lane misses it, so they trace rays of one direction octant from neighbouring points
// faster: the rays are sorted by octant within windows of this many rays (a stable
// counting sort, so each octant's rays stay in the points' order). 256 rays are 64 points
// of 4 AO rays, a few pixels of a tile row: wide enough that most octants fill whole
// packets, narrow enough that their origins stay close. Every packet returns each lane
// what that ray alone returns, so the order changes speed, never an answer.
constexpr std::size_t kOctantWindow = 256;

std::uint32_t direction_octant(const Vec3f& d) {
    return static_cast<std::uint32_t>(d.x < 0.0f) | (static_cast<std::uint32_t>(d.y < 0.0f) << 1) |
           (static_cast<std::uint32_t>(d.z < 0.0f) << 2);
}

// Rays whose directions are drawn about each point's normal, so neighbours' rays point every
// which way. (Shadow rays toward a light and mirror reflections from neighbouring points
// share their octants already; sorting them only cost time: 2-4 %.)
bool sorted_by_octant(RayType type, const TraceRoute& r) {
    const bool scattered = type == RayType::AmbientOcclusion || type == RayType::DiffuseBounce;
    return scattered && (r.mode == TraceMode::Simd || r.mode == TraceMode::Wide);
}

// Reorders `index` (rays of `rays`) by direction octant within each window of kOctantWindow.
void order_by_octant(std::span<const Ray> rays, std::vector<std::uint32_t>& index, std::vector<std::uint32_t>& scratch) {
    scratch.resize(index.size());
    std::array<std::uint8_t, kOctantWindow> octant;  // of each ray of the window
    for (std::size_t begin = 0; begin < index.size(); begin += kOctantWindow) {
        const std::size_t end = std::min(index.size(), begin + kOctantWindow);
        std::array<std::uint32_t, 9> start{};  // start[o + 1]: rays of octant o, then prefix sums
        for (std::size_t k = begin; k < end; ++k) {
            octant[k - begin] = static_cast<std::uint8_t>(direction_octant(rays[index[k]].dir));
            ++start[octant[k - begin] + 1u];
        }
        for (std::size_t o = 1; o < start.size(); ++o) start[o] += start[o - 1];
        for (std::size_t k = begin; k < end; ++k) scratch[begin + start[octant[k - begin]]++] = index[k];
    }
    index.swap(scratch);
}

}  // namespace

// Traces `rays` in at most two calls, one per route: the coherent ones in the caller's
// order (bundles stay whole), the others in packets sorted by octant (order_by_octant).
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

    // The rays of one route (`is_coherent`: 1 for the coherent ones), gathered (and sorted)
    // where they are not traced in place, traced, and counted; the time counted includes
    // the gathering, which is part of what the route costs.
    auto trace_route = [&](int is_coherent, bool all_rays) {
        const TraceRoute& r = routes[is_coherent];
        ensure_tree(r.tree);  // a lazy build is not trace time
        const double t0 = thread_cpu_seconds();
        const bool sorted = is_coherent == 0 && sorted_by_octant(type, r);
        std::size_t traced = rays.size();
        if (all_rays && !sorted) {
            trace(r, rays, results);
        } else {
            gathered_index_.clear();
            for (std::size_t i = 0; i < rays.size(); ++i) {
                if (all_rays || (coherent[i] != 0) == (is_coherent == 1)) gathered_index_.push_back(static_cast<std::uint32_t>(i));
            }
            if (sorted) order_by_octant(rays, gathered_index_, sort_scratch_);
            gathered_rays_.clear();
            for (const std::uint32_t i : gathered_index_) gathered_rays_.push_back(rays[i]);
            gathered_results.resize(gathered_rays_.size());
            trace(r, gathered_rays_, gathered_results);
            for (std::size_t k = 0; k < gathered_index_.size(); ++k) results[gathered_index_[k]] = gathered_results[k];
            traced = gathered_rays_.size();
        }
        const double dt = thread_cpu_seconds() - t0;
        const auto tree = static_cast<std::size_t>(r.tree);
        const auto mode = static_cast<std::size_t>(r.mode);
        type_counts.rays[tree][mode] += traced;
        type_counts.seconds[tree][mode] += dt;
    };

    const bool one_route = coherent_count == 0 || coherent_count == rays.size() ||
                           (routes[0].tree == routes[1].tree && routes[0].mode == routes[1].mode);
    if (one_route) {
        trace_route(coherent_count == rays.size() ? 1 : 0, true);
        return;
    }
    // Coherent rays first (BVH work of the tile before BSP work, §4.2), then the rest.
    trace_route(1, false);
    trace_route(0, false);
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
