#include "scene.h"

#include <algorithm>
#include <stdexcept>

#include "../accel/bvh_build.h"
#include "../accel/kd_build.h"
#include "../accel/kd_layout.h"
#include "../core/enum_names.h"
#include "trace_kernels.h"

namespace tandem {

TreeKind parse_tree(const std::string& name) {
    if (const auto tree = enum_from_name<TreeKind>(name, kTreeCount, tree_name)) return *tree;
    throw std::invalid_argument("unknown tree '" + name + "' (available: " +
                                quoted_enum_names<TreeKind>(kTreeCount, tree_name, ", ") + ")");
}

TraceMode parse_mode(const std::string& name) {
    if (const auto mode = enum_from_name<TraceMode>(name, kModeCount, mode_name)) return *mode;
    throw std::invalid_argument("unknown mode '" + name + "' (available: " +
                                quoted_enum_names<TraceMode>(kModeCount, mode_name, ", ") + ")");
}

const char* mode_name(TraceMode mode) {
    switch (mode) {
        case TraceMode::Single: return "single";
        case TraceMode::Simd: return "simd";
        case TraceMode::Bundle: return "bundle";
        case TraceMode::Wide: return "wide";
    }
    return "?";
}

const char* tree_name(TreeKind tree) {
    switch (tree) {
        case TreeKind::Bvh: return "bvh";
        case TreeKind::Bsp: return "bsp";
    }
    return "?";
}

Scene::Scene(std::vector<Vec3f> vertices, std::vector<std::uint32_t> indices, unsigned build_threads)
    : vertices_(std::move(vertices)), indices_(std::move(indices)), build_threads_(build_threads) {}

Vec3f Scene::geometric_normal(std::uint32_t prim) const {
    const std::size_t i = 3 * static_cast<std::size_t>(prim);  // 3 * prim overflows 32 bits past 1.4e9
    const Vec3f& p0 = vertices_[indices_[i]];
    const Vec3f& p1 = vertices_[indices_[i + 1]];
    const Vec3f& p2 = vertices_[indices_[i + 2]];
    return cross(p1 - p0, p2 - p0);
}

Vec3f Scene::surface_point(std::uint32_t prim, float u, float v) const {
    const std::size_t i = 3 * static_cast<std::size_t>(prim);
    const Vec3f& p0 = vertices_[indices_[i]];
    const Vec3f& p1 = vertices_[indices_[i + 1]];
    const Vec3f& p2 = vertices_[indices_[i + 2]];
    return p0 + (p1 - p0) * u + (p2 - p0) * v;
}

const Bvh& Scene::bvh(const std::atomic<bool>* cancel) const {
    const std::lock_guard<std::mutex> lock(build_mutex_);
    if (!bvh_) {
        BvhBuildConfig config;
        config.cancel = cancel;
        bvh_ = std::make_unique<Bvh>(build_bvh(vertices_, indices_, config));
    }
    return *bvh_;
}

const KdTree& Scene::kd_tree(const std::atomic<bool>* cancel) const {
    const std::lock_guard<std::mutex> lock(build_mutex_);
    if (!kd_) {
        KdBuildConfig config;
        config.threads = build_threads_;
        kd_ = std::make_unique<KdTree>(build_kd_tree(vertices_, indices_, config, cancel));
        order_kd_triangles_by_leaves(*kd_);
    }
    return *kd_;
}

bool Scene::is_built(TreeKind tree) const {
    const std::lock_guard<std::mutex> lock(build_mutex_);
    switch (tree) {
        case TreeKind::Bvh: return bvh_ != nullptr;
        case TreeKind::Bsp: return kd_ != nullptr;
    }
    return false;
}

std::optional<TreeStats> Scene::stats_if_built(TreeKind tree) const {
    const std::lock_guard<std::mutex> lock(build_mutex_);
    if (tree == TreeKind::Bvh && bvh_) return bvh_->stats;
    if (tree == TreeKind::Bsp && kd_) return kd_->stats;
    return std::nullopt;
}

TreeStats Scene::tree_stats(TreeKind tree) const {
    switch (tree) {
        case TreeKind::Bvh: return bvh().stats;
        case TreeKind::Bsp: return kd_tree().stats;
    }
    return {};
}

// Batch queries go to the kernels of the ISA chosen at run time (trace_kernels.h).
void Scene::intersect(std::span<const Ray> rays, std::span<Hit> hits, TreeKind tree, TraceMode mode, unsigned threads,
                      TraceStats& stats, unsigned bundle_side) const {
    active_trace_kernels().intersect_span(*this, rays, hits, tree, mode, threads, stats, bundle_side);
}

void Scene::occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TreeKind tree, TraceMode mode,
                     unsigned threads, TraceStats& stats, unsigned bundle_side) const {
    active_trace_kernels().occluded_span(*this, rays, occluded, tree, mode, threads, stats, bundle_side);
}

void Scene::intersect(const RayArrays& rays, const HitArrays& hits, TreeKind tree, TraceMode mode, unsigned threads,
                      TraceStats& stats, unsigned bundle_side) const {
    active_trace_kernels().intersect_arrays(*this, rays, hits, tree, mode, threads, stats, bundle_side);
}

void Scene::occluded(const RayArrays& rays, bool* occluded, TreeKind tree, TraceMode mode, unsigned threads,
                     TraceStats& stats, unsigned bundle_side) const {
    active_trace_kernels().occluded_arrays(*this, rays, occluded, tree, mode, threads, stats, bundle_side);
}

}  // namespace tandem
