#include "scene.h"

#include <algorithm>
#include <stdexcept>

#include "../accel/bvh_build.h"
#include "../accel/kd_build.h"
#include "../accel/kd_layout.h"
#include "../core/parallel.h"
#include "../traverse/bvh_bundle.h"
#include "../traverse/bvh_packet.h"
#include "../traverse/bvh_single.h"
#include "../traverse/kd_bundle.h"
#include "../traverse/kd_packet.h"
#include "../traverse/kd_single.h"

namespace tandem {
namespace {

// Rays per work chunk for batch queries: large enough to amortise the atomic fetch,
// small enough to balance two threads on a partially occluded batch; a multiple of the
// bundle size so chunks never split a bundle.
constexpr std::size_t kRayChunk = 4096;
static_assert(kRayChunk % (kMaxBundlePackets * kPacketWidth) == 0);
static_assert(kMaxBundlePackets * kPacketWidth == 16 * 16, "the widest bundle side is 16");

void store_hit(const PacketHits& best, int lane, Hit& out) {
    if (best.prim[lane] == kNoHit) {
        out = Hit{};
        return;
    }
    out = {best.t[lane], best.u[lane], best.v[lane], best.prim[lane]};
}

// Traces rays [begin, end) with the kernel of `mode`; `emit(i, hits, occluded, lane)`
// stores ray i's answer from lane `lane` of a packet result.
// The kernels of one tree, by mode.
struct BvhKernels {
    const Bvh& tree;
    template <Query Q>
    bool single(const Ray& r, Hit& h, TraceStats& s) const { return trace_bvh_single<Q>(tree, r, h, s); }
    template <Query Q>
    void packet(const RayPacket4& p, PacketHits& h, vbool4& o, TraceStats& s) const { trace_bvh_packet<Q>(tree, p, h, o, s); }
    template <Query Q>
    void bundle(const RayPacket4* p, int n, BundleResult& r, TraceStats& s) const { trace_bvh_bundle<Q>(tree, p, n, r, s); }
};

struct KdKernels {
    const KdTree& tree;
    template <Query Q>
    bool single(const Ray& r, Hit& h, TraceStats& s) const { return trace_kd_single<Q>(tree, r, h, s); }
    template <Query Q>
    void packet(const RayPacket4& p, PacketHits& h, vbool4& o, TraceStats& s) const { trace_kd_packet<Q>(tree, p, h, o, s); }
    template <Query Q>
    void bundle(const RayPacket4* p, int n, BundleResult& r, TraceStats& s) const { trace_kd_bundle<Q>(tree, p, n, r, s); }
};

template <Query kQuery, class Kernels, class Emit>
void trace_range(const Kernels& kernels, TraceMode mode, unsigned bundle_side, std::span<const Ray> rays,
                 std::size_t begin, std::size_t end, TraceStats& stats, const Emit& emit) {
    switch (mode) {
        case TraceMode::Single:
            for (std::size_t i = begin; i < end; ++i) {
                Hit hit;
                const bool found = kernels.template single<kQuery>(rays[i], hit, stats);
                emit.single(i, hit, found);
            }
            return;
        case TraceMode::Simd:
            for (std::size_t i = begin; i < end; i += kPacketWidth) {
                const int n = static_cast<int>(std::min<std::size_t>(kPacketWidth, end - i));
                const RayPacket4 packet(&rays[i], n);
                PacketHits best;
                begin_packet_search(packet, best);
                vbool4 occluded(false);
                kernels.template packet<kQuery>(packet, best, occluded, stats);
                for (int lane = 0; lane < n; ++lane) emit.lane(i + lane, best, occluded, lane);
            }
            return;
        case TraceMode::Bundle: {
            const std::size_t bundle_rays = std::size_t{bundle_side} * bundle_side;
            for (std::size_t i = begin; i < end; i += bundle_rays) {
                const std::size_t n = std::min<std::size_t>(bundle_rays, end - i);
                const int packet_count = static_cast<int>((n + kPacketWidth - 1) / kPacketWidth);
                RayPacket4 packets[kMaxBundlePackets];
                for (int p = 0; p < packet_count; ++p) {
                    const std::size_t first = i + static_cast<std::size_t>(p) * kPacketWidth;
                    packets[p].load(&rays[first], static_cast<int>(std::min<std::size_t>(kPacketWidth, end - first)));
                }
                BundleResult result;
                for (auto& occ : result.occluded) occ = vbool4(false);
                kernels.template bundle<kQuery>(packets, packet_count, result, stats);
                for (std::size_t k = 0; k < n; ++k) {
                    emit.lane(i + k, result.hits[k / kPacketWidth], result.occluded[k / kPacketWidth],
                              static_cast<int>(k % kPacketWidth));
                }
            }
            return;
        }
    }
}

// Where answers go: ray i's closest hit or occlusion flag.
struct HitSpanWriter {
    std::span<Hit> hits;
    void single(std::size_t i, const Hit& hit, bool found) const { hits[i] = found ? hit : Hit{}; }
    void lane(std::size_t i, const PacketHits& best, vbool4 /*occluded*/, int lane) const {
        store_hit(best, lane, hits[i]);
    }
};

struct HitArraysWriter {
    const HitArrays& out;
    void put(std::size_t i, const Hit& hit) const {
        out.t[i] = hit.t;
        out.prim[i] = hit.prim;
        out.u[i] = hit.u;
        out.v[i] = hit.v;
    }
    void single(std::size_t i, const Hit& hit, bool found) const { put(i, found ? hit : Hit{}); }
    void lane(std::size_t i, const PacketHits& best, vbool4 /*occluded*/, int lane) const {
        Hit hit;
        store_hit(best, lane, hit);
        put(i, hit);
    }
};

template <class Flag>
struct OcclusionWriter {
    Flag* occluded;
    void single(std::size_t i, const Hit& /*hit*/, bool found) const { occluded[i] = static_cast<Flag>(found); }
    void lane(std::size_t i, const PacketHits& /*best*/, vbool4 occ, int lane) const {
        occluded[i] = static_cast<Flag>(occ[lane]);
    }
};

// Rays of a batch, whichever way the caller holds them.
struct RaySpanSource {
    std::span<const Ray> rays;
    std::size_t size() const { return rays.size(); }
    // Rays [begin, end): a view into the caller's array.
    std::span<const Ray> chunk(std::size_t begin, std::size_t end, std::vector<Ray>& /*buffer*/) const {
        return rays.subspan(begin, end - begin);
    }
};

struct RayArraysSource {
    const RayArrays& rays;
    std::size_t size() const { return rays.count; }
    std::span<const Ray> chunk(std::size_t begin, std::size_t end, std::vector<Ray>& buffer) const {
        buffer.resize(end - begin);
        for (std::size_t i = begin; i < end; ++i) buffer[i - begin] = rays[i];
        return buffer;
    }
};

// Answers ray i of the chunk as ray (offset + i) of the batch.
template <class Sink>
struct OffsetSink {
    const Sink& sink;
    std::size_t offset;
    void single(std::size_t i, const Hit& hit, bool found) const { sink.single(offset + i, hit, found); }
    void lane(std::size_t i, const PacketHits& best, vbool4 occ, int lane) const { sink.lane(offset + i, best, occ, lane); }
};

template <Query kQuery, class Kernels, class Source, class Sink>
void trace_batch(const Kernels& kernels, const Source& source, const Sink& sink, TraceMode mode, unsigned bundle_side,
                 unsigned threads, TraceStats& stats) {
    if (!valid_bundle_side(bundle_side)) throw std::invalid_argument("bundle side must be 4, 8 or 16");
    const unsigned workers = threads ? threads : hardware_threads();
    std::vector<TraceStats> per_worker(workers);
    std::vector<std::vector<Ray>> buffers(workers);
    parallel_chunks(source.size(), kRayChunk, threads, [&](std::size_t begin, std::size_t end, unsigned worker) {
        const std::span<const Ray> rays = source.chunk(begin, end, buffers[worker]);
        trace_range<kQuery>(kernels, mode, bundle_side, rays, 0, rays.size(), per_worker[worker], OffsetSink<Sink>{sink, begin});
    });
    for (const TraceStats& s : per_worker) stats += s;
}

}  // namespace

TreeKind parse_tree(const std::string& name) {
    if (name == "bvh") return TreeKind::Bvh;
    if (name == "bsp") return TreeKind::Bsp;
    throw std::invalid_argument("unknown tree '" + name + "' (available: 'bvh', 'bsp')");
}

TraceMode parse_mode(const std::string& name) {
    if (name == "single") return TraceMode::Single;
    if (name == "simd") return TraceMode::Simd;
    if (name == "bundle") return TraceMode::Bundle;
    throw std::invalid_argument("unknown mode '" + name + "' (available: 'single', 'simd', 'bundle')");
}

const char* tree_name(TreeKind tree) {
    switch (tree) {
        case TreeKind::Bvh: return "bvh";
        case TreeKind::Bsp: return "bsp";
    }
    return "?";
}

Scene::Scene(std::vector<Vec3f> vertices, std::vector<std::uint32_t> indices)
    : vertices_(std::move(vertices)), indices_(std::move(indices)) {}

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
        kd_ = std::make_unique<KdTree>(build_kd_tree(vertices_, indices_, KdBuildConfig{}, cancel));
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

namespace {

// Runs `fn(kernels)` with the kernels of `tree`, building the tree on first use.
template <class Fn>
void with_kernels(const Scene& scene, TreeKind tree, Fn&& fn) {
    switch (tree) {
        case TreeKind::Bvh: return fn(BvhKernels{scene.bvh()});
        case TreeKind::Bsp: return fn(KdKernels{scene.kd_tree()});
    }
}

}  // namespace

void Scene::intersect(std::span<const Ray> rays, std::span<Hit> hits, TreeKind tree, TraceMode mode, unsigned threads,
                      TraceStats& stats, unsigned bundle_side) const {
    with_kernels(*this, tree, [&](const auto& k) {
        trace_batch<Query::Closest>(k, RaySpanSource{rays}, HitSpanWriter{hits}, mode, bundle_side, threads, stats);
    });
}

void Scene::occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded, TreeKind tree, TraceMode mode,
                     unsigned threads, TraceStats& stats, unsigned bundle_side) const {
    with_kernels(*this, tree, [&](const auto& k) {
        trace_batch<Query::Any>(k, RaySpanSource{rays}, OcclusionWriter<std::uint8_t>{occluded.data()}, mode, bundle_side,
                                threads, stats);
    });
}

void Scene::intersect(const RayArrays& rays, const HitArrays& hits, TreeKind tree, TraceMode mode, unsigned threads,
                      TraceStats& stats, unsigned bundle_side) const {
    with_kernels(*this, tree, [&](const auto& k) {
        trace_batch<Query::Closest>(k, RayArraysSource{rays}, HitArraysWriter{hits}, mode, bundle_side, threads, stats);
    });
}

void Scene::occluded(const RayArrays& rays, bool* occluded, TreeKind tree, TraceMode mode, unsigned threads,
                     TraceStats& stats, unsigned bundle_side) const {
    with_kernels(*this, tree, [&](const auto& k) {
        trace_batch<Query::Any>(k, RayArraysSource{rays}, OcclusionWriter<bool>{occluded}, mode, bundle_side, threads, stats);
    });
}

}  // namespace tandem
