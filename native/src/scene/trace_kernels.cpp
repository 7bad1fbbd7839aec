// The batch trace entry points, compiled once per instruction set (CMakeLists.txt builds
// this file as sse42, avx2 and avx512 objects; TANDEM_ISA names the copy). Only the
// kernels get the wider ISA: the standard library and Tandem's shared data types are
// included first and so compiled for the baseline, and the target pragma below applies to
// what follows -- the SIMD wrapper, the triangle tests and the traversals, all in the
// ISA's namespace (simd/isa.h). So no inline function shared with the rest of the module
// is ever emitted with instructions another CPU lacks (tests/test_isa.py checks the
// objects).
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <exception>
#include <mutex>
#include <span>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

#include "../accel/bvh_build.h"
#include "../accel/bvh_node.h"
#include "../accel/kd_node.h"
#include "../accel/stats.h"
#include "../core/bbox.h"
#include "../core/float_bounds.h"
#include "../core/parallel.h"
#include "../core/ray.h"
#include "../core/vec.h"
#include "../render/sampler.h"
#include "scene.h"
#include "trace_kernels.h"

#if defined(__x86_64__) || defined(_M_X64)
#include <immintrin.h>  // before the pragma: the intrinsics carry their own target attributes
#endif

// x86-64-v3 and x86-64-v4 feature sets, as the psABI levels define them.
#define TANDEM_TARGET_AVX2 "avx,avx2,fma,bmi,bmi2,lzcnt,movbe,f16c,popcnt,sse4.2"
#define TANDEM_TARGET_AVX512 TANDEM_TARGET_AVX2 ",avx512f,avx512vl,avx512bw,avx512dq,avx512cd"
// (_Pragma, because #pragma GCC target does not expand macros.)
#define TANDEM_PRAGMA(text) _Pragma(#text)
#if defined(TANDEM_ISA_AVX2)
#define TANDEM_KERNEL_TARGET TANDEM_TARGET_AVX2
#elif defined(TANDEM_ISA_AVX512)
#define TANDEM_KERNEL_TARGET TANDEM_TARGET_AVX512
#endif
#if defined(TANDEM_KERNEL_TARGET)
#if defined(__clang__)
#define TANDEM_TARGET_PUSH(features) \
    TANDEM_PRAGMA(clang attribute push(__attribute__((target(features))), apply_to = function))
#else
#define TANDEM_TARGET_PUSH(features) TANDEM_PRAGMA(GCC push_options) TANDEM_PRAGMA(GCC target(features))
#endif
TANDEM_TARGET_PUSH(TANDEM_KERNEL_TARGET)
#endif

#include "../simd/isa.h"
#include "../traverse/bvh_bundle.h"
#include "../traverse/bvh_packet.h"
#include "../traverse/bvh_single.h"
#include "../traverse/kd_bundle.h"
#include "../traverse/kd_packet.h"
#include "../traverse/kd_single.h"

namespace tandem {
TANDEM_ISA_BEGIN
namespace {


// Rays per work chunk for batch queries: large enough to amortise the atomic fetch,
// small enough to balance two threads on a partially occluded batch; a multiple of the
// bundle size so chunks never split a bundle.
constexpr std::size_t kRayChunk = 4096;
static_assert(kRayChunk % (kMaxBundlePackets * kPacketWidth) == 0);
static_assert(kMaxBundlePackets * kPacketWidth == 16 * 16, "the widest bundle side is 16");

template <class Hits>
void store_hit(const Hits& best, int lane, Hit& out) {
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
    template <Query Q, class VF>
    void packet(const RayPacket<VF>& p, PacketHitsOf<VF>& h, typename VF::Mask& o, TraceStats& s,
                BlockerCache& blockers) const {
        trace_bvh_packet<Q>(tree, p, h, o, s, &blockers);
    }
    template <Query Q>
    void bundle(const RayPacket4* p, int n, BundleResult& r, TraceStats& s) const { trace_bvh_bundle<Q>(tree, p, n, r, s); }
    static constexpr bool kHasWidePackets = true;
};

struct KdKernels {
    const KdTree& tree;
    template <Query Q>
    bool single(const Ray& r, Hit& h, TraceStats& s) const { return trace_kd_single<Q>(tree, r, h, s); }
    template <Query Q>
    void packet(const RayPacket4& p, PacketHits& h, vbool4& o, TraceStats& s, BlockerCache& /*blockers*/) const {
        trace_kd_packet<Q>(tree, p, h, o, s);
    }
    template <Query Q>
    void bundle(const RayPacket4* p, int n, BundleResult& r, TraceStats& s) const { trace_kd_bundle<Q>(tree, p, n, r, s); }
    // The kd-tree's packet kernel is 2x2 only (kd_packet.h).
    static constexpr bool kHasWidePackets = false;
};

// Packets of VF's width over rays [begin, end), each traced by the tree's packet kernel.
template <Query kQuery, class VF, class Kernels, class Emit>
void trace_packets(const Kernels& kernels, std::span<const Ray> rays, std::size_t begin, std::size_t end,
                   TraceStats& stats, const Emit& emit) {
    constexpr std::size_t kWidth = VF::kWidth;
    BlockerCache blockers;  // any-hit: the last blocking triangle, for the next packet
    for (std::size_t i = begin; i < end; i += kWidth) {
        const int n = static_cast<int>(std::min<std::size_t>(kWidth, end - i));
        const RayPacket<VF> packet(&rays[i], n);
        PacketHitsOf<VF> best;
        begin_packet_search(packet, best);
        typename VF::Mask occluded(false);
        kernels.template packet<kQuery>(packet, best, occluded, stats, blockers);
        for (int lane = 0; lane < n; ++lane) emit.lane(i + lane, best, occluded, lane);
    }
}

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
            trace_packets<kQuery, vfloat4>(kernels, rays, begin, end, stats, emit);
            return;
        case TraceMode::Wide:
            if constexpr (Kernels::kHasWidePackets) {
                trace_packets<kQuery, vfloatw>(kernels, rays, begin, end, stats, emit);
                return;
            } else {
                throw std::invalid_argument("mode 'wide' is the BVH's: the BSP's packets are 2x2 ('simd')");
            }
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
    template <class Hits, class Mask>
    void lane(std::size_t i, const Hits& best, Mask /*occluded*/, int lane) const {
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
    template <class Hits, class Mask>
    void lane(std::size_t i, const Hits& best, Mask /*occluded*/, int lane) const {
        Hit hit;
        store_hit(best, lane, hit);
        put(i, hit);
    }
};

template <class Flag>
struct OcclusionWriter {
    Flag* occluded;
    void single(std::size_t i, const Hit& /*hit*/, bool found) const { occluded[i] = static_cast<Flag>(found); }
    template <class Hits, class Mask>
    void lane(std::size_t i, const Hits& /*best*/, Mask occ, int lane) const {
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
    template <class Hits, class Mask>
    void lane(std::size_t i, const Hits& best, Mask occ, int lane) const {
        sink.lane(offset + i, best, occ, lane);
    }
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
        // The kernels count into a chunk's own stats on this worker's stack: the workers'
        // entries of per_worker share cache lines, and counting into them node by node
        // made two threads slower than one (the line bouncing between the cores).
        TraceStats chunk_stats;
        trace_range<kQuery>(kernels, mode, bundle_side, rays, 0, rays.size(), chunk_stats, OffsetSink<Sink>{sink, begin});
        per_worker[worker] += chunk_stats;
    });
    for (const TraceStats& s : per_worker) stats += s;
}

// Runs `fn(kernels)` with the kernels of `tree`, building the tree on first use.
template <class Fn>
void with_kernels(const Scene& scene, TreeKind tree, Fn&& fn) {
    switch (tree) {
        case TreeKind::Bvh: return fn(BvhKernels{scene.bvh()});
        case TreeKind::Bsp: return fn(KdKernels{scene.kd_tree()});
    }
}

void intersect_span(const Scene& scene, std::span<const Ray> rays, std::span<Hit> hits, TreeKind tree, TraceMode mode, unsigned threads,
                      TraceStats& stats, unsigned bundle_side) {
    with_kernels(scene, tree, [&](const auto& k) {
        trace_batch<Query::Closest>(k, RaySpanSource{rays}, HitSpanWriter{hits}, mode, bundle_side, threads, stats);
    });
}

void occluded_span(const Scene& scene, std::span<const Ray> rays, std::span<std::uint8_t> occluded, TreeKind tree, TraceMode mode,
                     unsigned threads, TraceStats& stats, unsigned bundle_side) {
    with_kernels(scene, tree, [&](const auto& k) {
        trace_batch<Query::Any>(k, RaySpanSource{rays}, OcclusionWriter<std::uint8_t>{occluded.data()}, mode, bundle_side,
                                threads, stats);
    });
}

void intersect_arrays(const Scene& scene, const RayArrays& rays, const HitArrays& hits, TreeKind tree, TraceMode mode, unsigned threads,
                      TraceStats& stats, unsigned bundle_side) {
    with_kernels(scene, tree, [&](const auto& k) {
        trace_batch<Query::Closest>(k, RayArraysSource{rays}, HitArraysWriter{hits}, mode, bundle_side, threads, stats);
    });
}

void occluded_arrays(const Scene& scene, const RayArrays& rays, bool* occluded, TreeKind tree, TraceMode mode, unsigned threads,
                     TraceStats& stats, unsigned bundle_side) {
    with_kernels(scene, tree, [&](const auto& k) {
        trace_batch<Query::Any>(k, RayArraysSource{rays}, OcclusionWriter<bool>{occluded}, mode, bundle_side, threads, stats);
    });
}

// SampleStream::point, included before the target pragma and so compiled for the
// baseline, is inlined here, where the loop is compiled for this ISA: the same integer
// operations, 4, 8 or 16 lanes at a time.
void sample_points(const std::uint32_t* __restrict shuffle, const std::uint32_t* __restrict scramble_x,
                   const std::uint32_t* __restrict scramble_y, const std::uint32_t* __restrict index, std::size_t count,
                   float* __restrict sx, float* __restrict sy) {
    for (std::size_t k = 0; k < count; ++k) {
        SampleStream::point({shuffle[k], scramble_x[k], scramble_y[k]}, index[k], sx[k], sy[k]);
    }
}

}  // namespace
TANDEM_ISA_END

#define TANDEM_CONCAT_(a, b) a##b
#define TANDEM_CONCAT(a, b) TANDEM_CONCAT_(a, b)
#define TANDEM_STRING_(a) #a
#define TANDEM_STRING(a) TANDEM_STRING_(a)

const TraceKernels& TANDEM_CONCAT(trace_kernels_, TANDEM_ISA)() {
    static const TraceKernels kernels{TANDEM_STRING(TANDEM_ISA), TANDEM_ISA::vfloatw::kWidth, &TANDEM_ISA::intersect_span, &TANDEM_ISA::occluded_span,
                                      &TANDEM_ISA::intersect_arrays, &TANDEM_ISA::occluded_arrays,
                                      &TANDEM_ISA::sample_points};
    return kernels;
}

}  // namespace tandem

#if defined(TANDEM_KERNEL_TARGET)
#if defined(__clang__)
#pragma clang attribute pop
#elif defined(__GNUC__)
#pragma GCC pop_options
#endif
#endif
