// The native scene: an indexed triangle mesh in world space plus its acceleration
// trees, each built lazily on first use.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "../accel/bvh_node.h"
#include "../accel/kd_node.h"
#include "../accel/stats.h"
#include "../core/ray.h"
#include "../core/vec.h"

namespace tandem {

enum class TreeKind {
    Bvh,  // binned-SAH bounding volume hierarchy: best for wide bundles (primary, shadow rays)
    Bsp,  // SAH kd-tree: best for single rays and 2x2 packets (incoherent secondary, AO, GI rays)
};
enum class TraceMode {
    Single,  // one ray at a time
    Simd,    // 2x2 SIMD packets: groups of 4 consecutive rays
    Bundle,  // bundles of side x side rays (8x8 by default): groups of side^2 consecutive rays,
             // each a run of packets of 4 consecutive rays
    Wide,    // BVH only: the widest packets of the ISA in use, groups of 16 (AVX-512), 8 (AVX2)
             // or 4 (SSE4.2) consecutive rays, one node or triangle test for all of them
};
constexpr std::size_t kTreeCount = 2;  // TreeKind values
constexpr std::size_t kModeCount = 4;  // TraceMode values

// Rays per side of a bundle: the paper's 8x8 by default; 4x4 and 16x16 for the packet-size
// comparison of its Fig. 4 (the kernels take up to 64 packets).
constexpr unsigned kDefaultBundleSide = 8;
constexpr bool valid_bundle_side(unsigned side) { return side == 4 || side == 8 || side == 16; }

TreeKind parse_tree(const std::string& name);   // throws std::invalid_argument
TraceMode parse_mode(const std::string& name);  // throws std::invalid_argument
const char* tree_name(TreeKind tree);
const char* mode_name(TraceMode mode);  // the name parse_mode takes

// A batch of rays given as the caller's flat arrays (origins and directions as N x 3
// floats; tmin and tmax per ray, or one value for all when the pointer is null). Rays are
// read chunk by chunk into small per-thread buffers, so a batch never needs a full copy.
struct RayArrays {
    const float* origins = nullptr;
    const float* directions = nullptr;
    const float* tmin = nullptr;
    const float* tmax = nullptr;
    float tmin_all = 0.0f;
    float tmax_all = kInfinity;
    std::size_t count = 0;

    Ray operator[](std::size_t i) const {
        return {{origins[3 * i], origins[3 * i + 1], origins[3 * i + 2]},
                {directions[3 * i], directions[3 * i + 1], directions[3 * i + 2]},
                tmin ? tmin[i] : tmin_all,
                tmax ? tmax[i] : tmax_all};
    }
};

// Closest-hit results as separate arrays (the layout numpy callers want).
struct HitArrays {
    float* t;
    std::int32_t* prim;
    float* u;
    float* v;
};

class Scene {
public:
    // Takes ownership of validated data: the caller (the bindings) checks ranges and finiteness.
    // `build_threads`: threads the tree builds may use (0 = all cores); the trees are the
    // same for any count.
    Scene(std::vector<Vec3f> vertices, std::vector<std::uint32_t> indices, unsigned build_threads = 0);

    std::size_t triangle_count() const { return indices_.size() / 3; }
    std::size_t vertex_count() const { return vertices_.size(); }
    std::span<const Vec3f> vertices() const { return vertices_; }
    std::span<const std::uint32_t> indices() const { return indices_; }

    // Geometric normal (not normalised) of triangle `prim`, from the original winding.
    Vec3f geometric_normal(std::uint32_t prim) const;
    // Hit point from barycentrics: more accurate than origin + t * dir.
    Vec3f surface_point(std::uint32_t prim, float u, float v) const;

    // The trees, each built on first call (thread-safe).
    // `cancel`, if given, aborts a build in progress (BuildCancelled); the next call rebuilds.
    const Bvh& bvh(const std::atomic<bool>* cancel = nullptr) const;
    const KdTree& kd_tree(const std::atomic<bool>* cancel = nullptr) const;
    bool is_built(TreeKind tree) const;
    TreeStats tree_stats(TreeKind tree) const;  // builds the tree if needed
    std::optional<TreeStats> stats_if_built(TreeKind tree) const;  // never builds

    // Batch queries. `threads` = 0 uses all cores; `bundle_side` applies to TraceMode::Bundle.
    void intersect(std::span<const Ray> rays, std::span<Hit> hits, TreeKind tree, TraceMode mode, unsigned threads,
                   TraceStats& stats, unsigned bundle_side = kDefaultBundleSide) const;
    void occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TreeKind tree, TraceMode mode,
                  unsigned threads, TraceStats& stats, unsigned bundle_side = kDefaultBundleSide) const;
    void intersect(const RayArrays& rays, const HitArrays& hits, TreeKind tree, TraceMode mode, unsigned threads,
                   TraceStats& stats, unsigned bundle_side = kDefaultBundleSide) const;
    void occluded(const RayArrays& rays, bool* occluded, TreeKind tree, TraceMode mode, unsigned threads,
                  TraceStats& stats, unsigned bundle_side = kDefaultBundleSide) const;

private:
    std::vector<Vec3f> vertices_;
    std::vector<std::uint32_t> indices_;
    unsigned build_threads_;
    mutable std::mutex build_mutex_;
    mutable std::unique_ptr<Bvh> bvh_;
    mutable std::unique_ptr<KdTree> kd_;
};

}  // namespace tandem
