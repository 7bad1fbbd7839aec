// The coupled strategy (the paper's §4 and Fig. 5): each ray type goes to the tree and
// packet size that suits it, and every batch is traced and counted per ray type.
//
//   ray type                       coupled       bvh           bsp
//   primary (8x8 bundles)          BVH bundle    BVH bundle    BSP bundle
//   shadow, from coherent points   BVH bundle    BVH bundle    BSP bundle
//   shadow, from other points      BSP 2x2       BVH 2x2       BSP 2x2
//   secondary, coherent bundles    BVH bundle    BVH bundle    BSP bundle
//   secondary, the rest            BSP 2x2       BVH 2x2       BSP 2x2
//   AO and GI                      BSP 2x2       BVH 2x2       BSP 2x2
//
// A coherent secondary bundle is the 64 reflection (or refraction) rays of a bundle whose
// rays all hit one homogeneous surface: coplanar triangles of one material (Fig. 7).
// AO and GI rays traced in packets are sorted by direction octant first (dispatch.cpp).
// Every tree and mode returns the same hits, so the strategy changes speed, never the image.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "../accel/stats.h"
#include "../core/ray.h"
#include "../scene/scene.h"

namespace tandem {

enum class RayType : std::uint8_t { Primary, Shadow, Secondary, AmbientOcclusion, DiffuseBounce };
constexpr std::size_t kRayTypeCount = 5;
const char* ray_type_name(RayType type);  // "primary", "shadow", "secondary", "ao", "gi"

enum class Strategy : std::uint8_t { Coupled, Bsp, Bvh };
constexpr std::size_t kStrategyCount = 3;  // Strategy values
Strategy parse_strategy(const std::string& name);  // throws std::invalid_argument
const char* strategy_name(Strategy strategy);

struct TraceRoute {
    TreeKind tree;
    TraceMode mode;
};
// Where `strategy` sends rays of `type` (`coherent`: a shadow or secondary bundle whose
// rays are coherent), with wide packets of `wide_width` rays available (TraceMode::Wide:
// 4, 8 or 16 by ISA; TraceKernels::wide_packet_width).
TraceRoute route(Strategy strategy, RayType type, bool coherent, int wide_width);

// Rays and trace seconds (CPU time of the worker threads, summed: core/cpu_clock.h) of one
// ray type, per route taken.
struct RayTypeCounts {
    std::array<std::array<std::uint64_t, kModeCount>, kTreeCount> rays{};
    std::array<std::array<double, kModeCount>, kTreeCount> seconds{};

    std::uint64_t total_rays() const;
    double total_seconds() const;
    RayTypeCounts& operator+=(const RayTypeCounts& o);
};

struct RayCounts {
    std::array<RayTypeCounts, kRayTypeCount> types{};
    TraceStats trace;  // traversal work over all types

    RayTypeCounts& of(RayType type) { return types[static_cast<std::size_t>(type)]; }
    const RayTypeCounts& of(RayType type) const { return types[static_cast<std::size_t>(type)]; }
    std::uint64_t total_rays() const;
    RayCounts& operator+=(const RayCounts& o);
};

// Traces the batches of one worker thread. Each ray is flagged coherent or not; the
// coherent ones (kept in their order, so 64-ray bundles stay whole) and the others take
// their own routes. A tree is built on the first batch routed to it, outside the timing.
class RayDispatcher {
public:
    RayDispatcher(const Scene& scene, Strategy strategy, int wide_width, const std::atomic<bool>* cancel)
        : scene_(scene), strategy_(strategy), wide_width_(wide_width), cancel_(cancel) {}

    void intersect(RayType type, std::span<const Ray> rays, std::span<const std::uint8_t> coherent,
                   std::span<Hit> hits, RayCounts& counts);
    void occluded(RayType type, std::span<const Ray> rays, std::span<const std::uint8_t> coherent,
                  std::span<std::uint8_t> blocked, RayCounts& counts);

private:
    template <class Result, class TraceFn>
    void split_by_route(RayType type, std::span<const Ray> rays, std::span<const std::uint8_t> coherent,
                        std::span<Result> results, std::vector<Result>& gathered_results, RayCounts& counts,
                        TraceFn&& trace);
    void ensure_tree(TreeKind tree) const;

    const Scene& scene_;
    Strategy strategy_;
    int wide_width_;
    const std::atomic<bool>* cancel_;
    std::vector<Ray> gathered_rays_;
    std::vector<std::uint32_t> gathered_index_;
    std::vector<std::uint32_t> sort_scratch_;
    std::vector<Hit> gathered_hits_;
    std::vector<std::uint8_t> gathered_blocked_;
};

}  // namespace tandem
