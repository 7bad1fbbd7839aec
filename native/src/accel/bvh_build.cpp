#include "bvh_build.h"

#include "../core/huge_pages.h"
#include "../core/prefetch.h"
#include "../core/ray.h"
#include "../simd/vfloat4.h"

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>

namespace tandem {
namespace {

constexpr int kMaxBins = 64;
constexpr int kAxes = 3;

// Subtrees of at most this many primitives are built by exact SAH sweeps over every split
// position instead of by bins. Most nodes are in such subtrees (on conference 192K of the
// 222K nodes that get a split evaluated have at most 16 primitives), and for them sorting
// a few centroids costs less than clearing and sweeping 3 x 32 bins. The sweep sees every
// split the bins see, so its choice is never worse.
constexpr std::uint32_t kSmallSubtreePrims = 16;

// One primitive as the builder sees it, laid out like a BvhNode: its box, with the
// primitive's index in the lower corner's spare fourth word. Partitioning moves box and
// index together, so every pass streams through one array instead of gathering boxes
// through a permutation.
struct alignas(16) PrimRef {
    float lower[3];
    std::uint32_t prim;
    float upper[3];
    float zero = 0.0f;  // lane 3 of the upper corner: a plain 0, so centroid arithmetic stays cheap
};
static_assert(sizeof(PrimRef) == 32, "a PrimRef is two SIMD registers");

// memcpy rather than a float load of the struct: `prim` is not a float object. Compilers
// turn it into one unaligned load.
vfloat4 lower_of(const PrimRef& r) {
    float v[4];
    std::memcpy(v, &r, sizeof v);
    return vfloat4::load(v);
}
vfloat4 upper_of(const PrimRef& r) { return vfloat4::load(r.upper); }

// Lower/2 + upper/2, which cannot overflow, unlike (lower + upper)/2. Lane 3 of the lower
// corner holds the primitive index: cleared first, as its bit pattern is a denormal that
// would make the multiply slow (or a NaN).
vfloat4 centroid_of(vfloat4 lower, vfloat4 upper) { return clear_lane3(lower) * vfloat4(0.5f) + upper * vfloat4(0.5f); }

// A box in two SIMD registers; lane 3 is not part of it. Starts empty (+inf, -inf).
struct Box4 {
    vfloat4 lower{kInfinity};
    vfloat4 upper{-kInfinity};

    void grow(vfloat4 lo, vfloat4 hi) {
        lower = vmin(lower, lo);
        upper = vmax(upper, hi);
    }
    void grow(const Box4& b) { grow(b.lower, b.upper); }
    void grow(vfloat4 p) { grow(p, p); }
    vfloat4 extent() const { return upper - lower; }
};

// BBox::half_area's arithmetic for a non-empty box.
float half_area(const Box4& b) {
    const vfloat4 e = b.extent();
    const float ex = e[0], ey = e[1], ez = e[2];
    return ex * ey + ey * ez + ez * ex;
}

void store_box(const Box4& b, BvhNode& node) {
    float lo[4], hi[4];
    b.lower.store(lo);
    b.upper.store(hi);
    for (int a = 0; a < kAxes; ++a) {
        node.lower[a] = lo[a];
        node.upper[a] = hi[a];
    }
}

// Twice a primitive's centroid, lower + upper (lane 3 cleared, see centroid_of): the
// binning's key. Scaling by 2 is exact, so where nothing overflows or is denormal,
// (2c - 2 origin) * (scale / 2) rounds to exactly (c - origin) * scale, with two
// operations fewer per primitive (binning: 3.3 -> 3.15 ns per primitive). Where
// lower + upper overflows, the coordinate is +-inf or NaN, which the clamp takes to a
// bin; binning and partition compute it alike, which is all that correctness needs.
vfloat4 doubled_centroid_of(vfloat4 lower, vfloat4 upper) { return clear_lane3(lower) + upper; }

// Where a range's centroids fall on a grid of equal bins per axis between the range's
// smallest and largest centroid: bin = clamp(int((c - origin) * scale), 0, bins - 1),
// computed as clamp(int((2c - 2 origin) * (scale / 2)), ...) (see doubled_centroid_of).
struct CentroidBinning {
    vfloat4 twice_origin4, half_scale4, last_bin4;  // 2 origin, scale / 2
    int bins = 0;
    int usable_bits = 0;  // bit a: axis a can be binned

    CentroidBinning(const Box4& centroids, int bin_count) : bins(bin_count) {
        // Origin and scale are 0 on an axis that cannot be binned: everything lands in bin 0
        // there, and (2c - 0) * 0 stays 0 (or is NaN where 2c overflows, which the clamp
        // takes to bin 0), where (2c - 2 origin) could overflow to inf for any primitive.
        float origin[4] = {0.0f, 0.0f, 0.0f, 0.0f};
        float scale[4] = {0.0f, 0.0f, 0.0f, 0.0f};
        float lower[4], extent[4];
        centroids.lower.store(lower);
        centroids.extent().store(extent);
        for (int a = 0; a < kAxes; ++a) {
            const float s = static_cast<float>(bins) / extent[a];
            // An axis without extent, or with one so large or so small that the scale is not
            // finite, has no usable bins.
            if (extent[a] > 0.0f && std::isfinite(extent[a]) && std::isfinite(s)) {
                usable_bits |= 1 << a;
                origin[a] = lower[a];
                scale[a] = s;
            }
        }
        twice_origin4 = vfloat4::load(origin) * vfloat4(2.0f);
        half_scale4 = vfloat4::load(scale) * vfloat4(0.5f);
        last_bin4 = vfloat4(static_cast<float>(bins - 1));
    }

    // The bin coordinate of a doubled centroid, clamped in float: converting an
    // out-of-range float to int is undefined. A NaN coordinate (inf - inf, or inf * 0 on
    // an axis that cannot be binned) becomes bin 0.
    vfloat4 bin_coordinates(vfloat4 doubled_centroid) const {
        return vmin(max_or_low((doubled_centroid - twice_origin4) * half_scale4, vfloat4(0.0f)), last_bin4);
    }
};

// Whether a primitive's centroid falls in a bin below `bin` on usable `axis`, with the
// binning's arithmetic but no conversion to int: for a clamped coordinate x >= 0, int(x) <
// bin exactly when x < bin.
struct GoesLeft {
    int axis;
    float twice_origin, half_scale, threshold;

    GoesLeft(const CentroidBinning& map, int split_axis, int bin)
        : axis(split_axis),
          twice_origin(map.twice_origin4[split_axis]),
          half_scale(map.half_scale4[split_axis]),
          threshold(static_cast<float>(bin)) {}
    // A NaN coordinate goes left, as the clamp puts it in bin 0.
    bool operator()(const PrimRef& r) const {
        return !((r.lower[axis] + r.upper[axis] - twice_origin) * half_scale >= threshold);
    }
};

// Per axis and bin: the box of the primitives whose centroids fall in it, and their count.
// The count rides in the upper corner's spare lane 3: growing the box there is max(count,
// 0) = count (a PrimRef's upper lane 3 is 0), and one vector add of (0, 0, 0, 1) counts
// the primitive, where a separate counter cost a read-modify-write of memory. (A float
// counts exactly to 2^24 primitives per bin; past that only the SAH estimate rounds.)
// Bin b of an axis sits at index kBinStride * b of the flat array, so binning computes
// that one index per primitive and axis in SIMD and grows the bin at base + index.
constexpr int kBinStrideLog2 = 3;
constexpr int kBinStride = 1 << kBinStrideLog2;  // the floats of one bin (lower xyz_, upper xyz + count)
// One bin more than the most an axis uses: with exactly kMaxBins, axes 0 and 2 sat 4 KiB
// apart, and the CPU took a bin of one for a bin of the other that it was still storing
// (4K aliasing), stalling the load.
constexpr int kAxisBinSlots = kMaxBins + 1;
struct Bins {
    // Two copies while binning (see bin_primitives); the sweep reads the first.
    alignas(16) float box[2][kAxes][kAxisBinSlots * kBinStride];

    Box4 bin_box(int axis, int bin) const {  // lane 3 of the upper corner: the count
        const float* at = box[0][axis] + kBinStride * bin;
        return {vfloat4::load(at), vfloat4::load(at + 4)};
    }
    float bin_count(int axis, int bin) const { return box[0][axis][kBinStride * bin + 7]; }
};

// Ranges of at least this many primitives are binned into two copies of the bins (see
// bin_primitives); below it, clearing and merging the second copy costs more than it saves.
constexpr std::uint32_t kTwoBinCopiesMinPrims = 256;

// One pass over the range: every primitive's box grows its centroid's bin on each axis.
// The bin indices of a block of primitives are computed first and the bins grown after:
// with the addresses known early, a bin grown by consecutive primitives (the common case
// in a coherent mesh) forwards from the store to the next load, where computing each
// address just before its load made the CPU mispredict the dependence (2.6x slower). In a
// large range consecutive primitives grow different copies of the bins, which halves the
// chains of load, min/max and store through one bin (4.4 -> 3.2 ns per primitive).
void bin_primitives(const PrimRef* refs, std::uint32_t count, const CentroidBinning& map, Bins& bins) {
    const int copies = count >= kTwoBinCopiesMinPrims ? 2 : 1;
    const vfloat4 empty_lower(kInfinity), empty_upper(-kInfinity, -kInfinity, -kInfinity, 0.0f);
    for (int c = 0; c < copies; ++c) {
        for (int a = 0; a < kAxes; ++a) {
            for (int b = 0; b < map.bins; ++b) {
                empty_lower.store(bins.box[c][a] + kBinStride * b);
                empty_upper.store(bins.box[c][a] + kBinStride * b + 4);
            }
        }
    }
    constexpr std::uint32_t kBlock = 64;  // 1 KiB of indices: stays in L1 beside the bins
    // References are prefetched this far ahead while the indices are computed: a
    // large range comes from L3 or memory, and the hardware prefetcher alone left the
    // index loop waiting on its loads (conference: 2-3 % of the build; 512 B or 2 KiB ahead
    // gained half as much).
    constexpr std::size_t kPrefetchBytes = 1024;
    const vfloat4 one_more(0.0f, 0.0f, 0.0f, 1.0f);
    std::int32_t index[kBlock][4];
    const auto grow = [&](int copy, const PrimRef& r, const std::int32_t* bin_index) {
        const vfloat4 lo = lower_of(r), hi = upper_of(r);
        for (int a = 0; a < kAxes; ++a) {
            float* at = bins.box[copy][a] + bin_index[a];
            // The primitive's corner first: SSE's min/max then overwrite the register just
            // loaded rather than a copy of the corner, which all three axes reuse.
            vmin(lo, vfloat4::load(at)).store(at);
            (vmax(hi, vfloat4::load(at + 4)) + one_more).store(at + 4);
        }
    };
    for (std::uint32_t start = 0; start < count; start += kBlock) {
        const PrimRef* block = refs + start;
        const std::uint32_t size = std::min(kBlock, count - start);
        for (std::uint32_t k = 0; k < size; ++k) {
            prefetch_ahead(block + k, kPrefetchBytes);
            const vfloat4 bin = map.bin_coordinates(doubled_centroid_of(lower_of(block[k]), upper_of(block[k])));
            store_truncated_shifted<kBinStrideLog2>(bin, index[k]);  // bin * kBinStride
        }
        std::uint32_t k = 0;
        if (copies == 2) {
            for (; k + 2 <= size; k += 2) {
                grow(0, block[k], index[k]);
                grow(1, block[k + 1], index[k + 1]);
            }
        }
        for (; k < size; ++k) grow(0, block[k], index[k]);
    }
    if (copies == 2) {
        for (int a = 0; a < kAxes; ++a) {
            for (int b = 0; b < map.bins; ++b) {
                float* into = bins.box[0][a] + kBinStride * b;
                const float* from = bins.box[1][a] + kBinStride * b;
                vmin(vfloat4::load(from), vfloat4::load(into)).store(into);
                // Lanes 0-2 the larger upper bound, lane 3 the sum of the counts.
                const vfloat4 upper_into = vfloat4::load(into + 4), upper_from = vfloat4::load(from + 4);
                select(vbool4::from_bits(0x7), vmax(upper_from, upper_into), upper_into + upper_from).store(into + 4);
            }
        }
    }
}

struct SplitChoice {
    int axis = -1;
    // Binned: primitives in bins [0, position) go left. Exact: the first `position` in the
    // axis' centroid order go left.
    std::uint32_t position = 0;
    float cost = kInfinity;  // area-weighted primitive counts; constant factors are the caller's
};

// The half areas of three boxes at once (lane a: boxes[a]), with BBox::half_area's
// arithmetic lane by lane.
vfloat4 half_areas(const Box4 (&boxes)[kAxes]) {
    vfloat4 x, y, z;
    transpose3(boxes[0].extent(), boxes[1].extent(), boxes[2].extent(), x, y, z);
    return x * y + y * z + z * x;
}

// The sweeps of the three axes run side by side, one SIMD lane per axis. This keeps, per
// axis, the first split position of lowest cost, so the choice is the one a sweep axis by
// axis and position by position would make.
struct AxisSweepMinimum {
    vfloat4 cost{kInfinity};
    vfloat4 position{0.0f};

    // `usable` lanes take part; NaN costs never win.
    void update(vfloat4 costs, vbool4 usable, std::uint32_t at) {
        const vbool4 better = usable & (costs < cost);
        cost = select(better, costs, cost);
        position = select(better, vfloat4(static_cast<float>(at)), position);
    }
    // The lowest cost over the axes; a tie goes to the lower axis. Without a branch per
    // axis: which axis wins is what a predictor cannot know.
    SplitChoice choice() const {
        const float lowest = reduce_min(cost);  // lane 3 is never updated: +inf
        const int at_lowest = (cost == vfloat4(lowest)).bits() & 0x7;
        if (!(lowest < kInfinity) || at_lowest == 0) return {};
        const int axis = first_lane(at_lowest);
        float positions[4];
        position.store(positions);
        return {axis, static_cast<std::uint32_t>(positions[axis]), lowest};
    }
};

// Sweeps the bins of every usable axis and returns the split with the lowest SAH cost.
SplitChoice best_binned_split(const Bins& bins, const CentroidBinning& map) {
    const int n = map.bins;
    const vbool4 usable = vbool4::from_bits(map.usable_bits);
    // area * count of a side per axis; 0 for a side without primitives, whose box is empty.
    const auto side_costs = [](const Box4 (&side)[kAxes], const float (&counts)[kAxes]) {
        const vfloat4 c(counts[0], counts[1], counts[2], 0.0f);
        return select(c > vfloat4(0.0f), half_areas(side) * c, vfloat4(0.0f));
    };
    vfloat4 right_cost[kMaxBins];  // right_cost[b]: per axis, area * count of bins [b, n)
    Box4 side[kAxes];
    float counts[kAxes] = {0.0f, 0.0f, 0.0f};
    for (int b = n - 1; b > 0; --b) {
        for (int a = 0; a < kAxes; ++a) {
            side[a].grow(bins.bin_box(a, b));
            counts[a] += bins.bin_count(a, b);
        }
        right_cost[b] = side_costs(side, counts);
    }
    AxisSweepMinimum best;
    for (int a = 0; a < kAxes; ++a) {
        side[a] = Box4{};
        counts[a] = 0.0f;
    }
    for (int b = 1; b < n; ++b) {
        for (int a = 0; a < kAxes; ++a) {
            side[a].grow(bins.bin_box(a, b - 1));
            counts[a] += bins.bin_count(a, b - 1);
        }
        best.update(side_costs(side, counts) + right_cost[b], usable, static_cast<std::uint32_t>(b));
    }
    return best.choice();
}

struct BuildTask {
    std::uint32_t node;
    std::uint32_t begin, end;
    std::uint32_t depth;
    Box4 bounds;     // of the primitives' boxes (already stored in the node)
    Box4 centroids;  // of the primitives' centroids
};

// The two halves of a split range, ready to become the children's tasks.
struct SplitRanges {
    std::uint32_t mid;
    Box4 left_bounds, right_bounds, left_centroids, right_centroids;
};

// The centroid bounds of a range. Four accumulators take turns, so that the min/max of
// consecutive primitives do not wait on each other (one accumulator made this a chain of
// one min/max latency per primitive).
Box4 centroid_bounds(const PrimRef* refs, std::uint32_t begin, std::uint32_t end) {
    constexpr std::uint32_t kLanes = 4;
    Box4 acc[kLanes];
    std::uint32_t i = begin;
    for (; i + kLanes <= end; i += kLanes) {
        for (std::uint32_t k = 0; k < kLanes; ++k) acc[k].grow(centroid_of(lower_of(refs[i + k]), upper_of(refs[i + k])));
    }
    for (; i < end; ++i) acc[0].grow(centroid_of(lower_of(refs[i]), upper_of(refs[i])));
    for (std::uint32_t k = 1; k < kLanes; ++k) acc[0].grow(acc[k]);
    return acc[0];
}

// A child of at least this many primitives takes as its centroid bounds its parent's,
// clipped to its own box (see clipped_centroids), instead of a pass over its range: that
// pass streams its range at L2 or memory speed (8,192 references are 256 KiB, five times
// the 48 KiB L1 data cache of the machine measured), while in such a child the primitives
// are small against its box, so the clipped bounds are close to exact and the bins move a
// little. Below this size the pass is cheap. Conference builds 10-11 % faster with this
// and the other changes of its commit, 2 % of it from 8,192 rather than 65,536. The bins'
// small moves change the tree: SAH cost -2.3 % on conference, -0.5 % on sibenik, +0.1 %
// on bunny at 8,192, and +0.2 % / -0.6 % at 1,024, +1.9 % / 0 % at 16,384 (conference /
// sibenik), a chaotic response to the bins in both directions rather than a gain or loss
// of quality.
constexpr std::uint32_t kClippedCentroidsMinPrims = 8192;

// Whether a side of a split gets its centroid bounds by a pass over its range: the small
// subtree builder ranks its own centroids, and large sides are clipped (see above).
bool needs_centroid_pass(std::uint32_t count) {
    return count > kSmallSubtreePrims && count < kClippedCentroidsMinPrims;
}

// Bounds for a child's centroids: its parent's centroid bounds, clipped to the child's box.
// They hold every centroid lower/2 + upper/2 of the child's primitives, which rounds to
// within the primitive's box, except for subnormal coordinates, where halving rounds (a box
// at the smallest subnormal has centroid 0): such a centroid's bin coordinate is clamped
// into the grid, so it costs nothing but a slightly worse bin.
Box4 clipped_centroids(const Box4& parent_centroids, const Box4& child_box) {
    return {vmax(parent_centroids.lower, child_box.lower), vmin(parent_centroids.upper, child_box.upper)};
}

// Partitions [begin, end) in place (Hoare) so that the primitives whose centroid's bin on
// `axis` is below `bin` come first, then takes the centroid bounds of each side that
// needs_centroid_pass. (The child boxes are the bins' and the clipped centroid bounds
// are filled in by the caller.) The bounds come in their own pass: grown inside the
// partition loop they made it wait on min/max chains.
SplitRanges partition_by_bin(PrimRef* refs, std::uint32_t begin, std::uint32_t end, const CentroidBinning& map,
                             int axis, int bin) {
    const GoesLeft goes_left(map, axis, bin);
    PrimRef* i = refs + begin;
    PrimRef* j = refs + end;
    while (true) {
        while (i < j && goes_left(*i)) ++i;
        while (i < j && !goes_left(*(j - 1))) --j;
        if (i == j) break;
        std::swap(*i, *(j - 1));
        ++i;
        --j;
    }
    SplitRanges out{};
    out.mid = static_cast<std::uint32_t>(i - refs);
    // Small sides rank their own centroids, large ones get clipped bounds (needs_centroid_pass).
    if (needs_centroid_pass(out.mid - begin)) out.left_centroids = centroid_bounds(refs, begin, out.mid);
    if (needs_centroid_pass(end - out.mid)) out.right_centroids = centroid_bounds(refs, out.mid, end);
    return out;
}

// The boxes and centroid bounds of a range, in one pass.
void bounds_of(const PrimRef* refs, std::uint32_t begin, std::uint32_t end, Box4& bounds, Box4& centroids) {
    bounds = Box4{};
    centroids = Box4{};
    for (std::uint32_t i = begin; i < end; ++i) {
        const vfloat4 lo = lower_of(refs[i]), hi = upper_of(refs[i]);
        bounds.grow(lo, hi);
        centroids.grow(centroid_of(lo, hi));
    }
}

// No usable SAH split (coincident centroids, the depth limit, or every primitive in one
// bin): split the range at its median along the widest centroid axis. This always halves
// the range, so the build terminates with a bounded depth.
SplitRanges median_split(PrimRef* refs, std::uint32_t begin, std::uint32_t end, const Box4& centroids) {
    float extent[4];
    centroids.extent().store(extent);
    const int axis = max_axis({extent[0], extent[1], extent[2]});
    SplitRanges out{};
    out.mid = begin + (end - begin) / 2;
    const auto key = [axis](const PrimRef& r) { return r.lower[axis] * 0.5f + r.upper[axis] * 0.5f; };
    std::nth_element(refs + begin, refs + out.mid, refs + end,
                     [&](const PrimRef& a, const PrimRef& b) { return key(a) < key(b); });
    bounds_of(refs, begin, out.mid, out.left_bounds, out.left_centroids);
    bounds_of(refs, out.mid, end, out.right_bounds, out.right_centroids);
    return out;
}

bool centroids_coincide(const Box4& centroids) {
    float e[4];
    centroids.extent().store(e);
    return !(std::max(e[0], std::max(e[1], e[2])) > 0.0f);
}

double half_area_in_double(const BvhNode& node) {
    double e[3];
    for (int a = 0; a < 3; ++a) e[a] = std::max(0.0, static_cast<double>(node.upper[a]) - node.lower[a]);
    return e[0] * e[1] + e[1] * e[2] + e[2] * e[0];
}

// The SAH cost of a tree (BvhTopology::sah_cost) summed node by node: each node's cost
// weighted by its area, divided by the root's at the end; a root without area weights
// every node 1 (children lie inside their parent, so none of them has area either).
struct SahCostSum {
    double area_weighted = 0.0, unweighted = 0.0;

    void add(const BvhNode& node, float cost) {
        area_weighted += half_area_in_double(node) * cost;
        unweighted += cost;
    }
    double cost(const BvhNode& root) const {
        if (root.bounds().empty()) return 0.0;
        const double root_area = half_area_in_double(root);
        return root_area > 0.0 ? area_weighted / root_area : unweighted;
    }
};

// The builder's settings, clamped, and the SAH termination test.
struct BuildParams {
    int bins;
    std::uint32_t max_leaf;
    std::uint32_t sah_depth_limit;
    float traversal_cost, intersection_cost;

    // Bins for a range of `count` primitives: config.bins, but no more than one per
    // kPrimsPerBin primitives (and at least kMinBins). A small range fills few of 32 bins,
    // while the sweep costs the same for every bin, empty or not: with conference's 22K
    // ranges of 17 to 64 primitives that made the sweep 10 % of the build. Their SAH cost
    // moved by under 0.3 % either way (conference, sibenik, bunny).
    static constexpr int kPrimsPerBin = 4;
    static constexpr int kMinBins = 8;
    int bins_for(std::uint32_t count) const {
        return std::clamp(static_cast<int>(std::min<std::uint32_t>(count, 1u << 20)) / kPrimsPerBin,
                          std::min(kMinBins, bins), bins);
    }

    explicit BuildParams(const BvhBuildConfig& config)
        : bins(std::clamp(config.bins, 2, kMaxBins)),
          max_leaf(std::clamp<std::uint32_t>(config.max_leaf_size, 1, kMaxLeafTriangles)),
          sah_depth_limit(config.sah_depth_limit),
          traversal_cost(config.traversal_cost),
          intersection_cost(config.intersection_cost) {}

    // A node of at most max_leaf primitives becomes a leaf when testing them all costs no
    // more than traversing its best split (of area-weighted cost `split_area_cost`).
    bool leaf_is_cheaper(std::uint32_t count, const Box4& bounds, float split_area_cost) const {
        if (count > max_leaf) return false;
        const float node_area = half_area(bounds);
        const float leaf_cost = intersection_cost * static_cast<float>(count);
        const float split_cost =
            node_area > 0.0f ? traversal_cost + intersection_cost * split_area_cost / node_area : kInfinity;
        return leaf_cost <= split_cost;
    }
};

// Fills the flattened node array in depth-first order (children adjacent, the left
// subtree first) and keeps the leaf statistics and the tree's SAH cost, summed as each node
// is decided while its box is still in the cache (a pass over the finished array read it
// back from memory: 3 % of conference's build).
struct NodeWriter {
    BvhTopology topo;
    double leaf_depth_sum = 0.0;
    float traversal_cost, intersection_cost;
    SahCostSum sah;

    NodeWriter(float traversal, float intersection) : traversal_cost(traversal), intersection_cost(intersection) {}

    void make_leaf(std::uint32_t node, std::uint32_t first, std::uint32_t count, std::uint32_t depth) {
        topo.nodes[node].first = first;
        topo.nodes[node].count = count;
        ++topo.leaves;
        leaf_depth_sum += depth;
        topo.max_depth = std::max(topo.max_depth, depth);
        sah.add(topo.nodes[node], intersection_cost * static_cast<float>(count));
    }
    // Returns the left child's index; the right child's is one more.
    std::uint32_t make_children(std::uint32_t node, const Box4& left_bounds, const Box4& right_bounds) {
        const auto left = static_cast<std::uint32_t>(topo.nodes.size());
        topo.nodes.emplace_back();
        topo.nodes.emplace_back();
        store_box(left_bounds, topo.nodes[left]);
        store_box(right_bounds, topo.nodes[left + 1]);
        topo.nodes[node].first = left;
        topo.nodes[node].count = 0;
        sah.add(topo.nodes[node], traversal_cost);
        return left;
    }
};

// The positions 0, 1, ..., kSmallSubtreePrims - 1 as floats, for lane-wise comparisons.
constexpr std::array<float, kSmallSubtreePrims> kLanePositions = [] {
    std::array<float, kSmallSubtreePrims> p{};
    for (std::uint32_t i = 0; i < kSmallSubtreePrims; ++i) p[i] = static_cast<float>(i);
    return p;
}();

// One bit per rank in an axis' centroid order.
using RankSet = std::uint32_t;
static_assert(kSmallSubtreePrims <= 32, "a subtree's ranks must fit a RankSet");
static_assert(kSmallSubtreePrims % 4 == 0, "the rank count reads whole vectors of keys");

// Builds a small subtree from local copies of its primitives. The centroids are ranked
// once per axis. A node is then, per axis, the set of ranks its primitives hold: walking
// the set bits in order visits them in that axis' centroid order, and a split builds its
// children's sets with a few bit operations, so no node below sorts or moves anything.
class SmallSubtreeBuilder {
public:
    SmallSubtreeBuilder(const BuildParams& params, NodeWriter& out) : params_(params), out_(out) {}

    void build(PrimRef* refs, std::uint32_t begin, std::uint32_t count, std::uint32_t node, std::uint32_t depth,
               const Box4& bounds) {
        refs_ = refs;
        next_leaf_prim_ = begin;
        gather(refs + begin, count);
        const RankSet all = count == 32 ? ~RankSet{0} : (RankSet{1} << count) - 1;  // ranks 0 .. count - 1
        build_node(node, {all, all, all}, depth, bounds);
    }

private:
    struct NodeSet {
        RankSet ranks[kAxes];  // bit r of ranks[a]: the primitive at rank r on axis a is in the node
    };

    void gather(const PrimRef* refs, std::uint32_t count) {
        for (std::uint32_t i = 0; i < count; ++i) {
            ref_[i] = refs[i];
            box_[i] = {lower_of(refs[i]), upper_of(refs[i])};
            area_[i] = half_area(box_[i]);
            float c[4];
            centroid_of(box_[i].lower, box_[i].upper).store(c);
            for (int a = 0; a < kAxes; ++a) key_[a][i] = c[a];
        }
        // Past the end the keys are +inf, above every (finite) centroid: they rank last,
        // and the rank count below can read whole vectors.
        for (int a = 0; a < kAxes; ++a) std::fill(key_[a] + count, key_[a] + kSmallSubtreePrims, kInfinity);
        for (int a = 0; a < kAxes; ++a) rank_by_key(a, count);
    }

    // Ranks the primitives by one axis' centroids, stably: primitive i comes after every
    // j < i with key_j <= key_i and every j > i with key_j < key_i. Counted four at a time
    // in SIMD (the +inf padding of the last vector ranks last): no data-dependent branch,
    // where an insertion sort mispredicted about once per element.
    void rank_by_key(int axis, std::uint32_t count) {
        const float* key = key_[axis];
        for (std::uint32_t i = 0; i < count; ++i) {
            const vfloat4 ki(key[i]);
            const vfloat4 position(static_cast<float>(i));
            int rank = 0;
            for (std::uint32_t v = 0; v < count; v += 4) {
                const vfloat4 kj = vfloat4::load(key + v);
                const vbool4 before = vfloat4::load(kLanePositions.data() + v) < position;
                rank += std::popcount(static_cast<unsigned>(select(before, kj <= ki, kj < ki).bits()));
            }
            rank_[axis][i] = static_cast<std::uint8_t>(rank);
            by_rank_[axis][rank] = static_cast<std::uint8_t>(i);
        }
    }

    // The lowest and highest rank of a non-empty set. (The extra bits change nothing for a
    // non-empty set; they keep an empty one's index in range for the compiler's bounds checks.)
    static int lowest(RankSet s) { return std::countr_zero(s | (RankSet{1} << (kSmallSubtreePrims - 1))); }
    static int highest(RankSet s) { return std::bit_width(s | 1u) - 1; }

    void build_node(std::uint32_t node, const NodeSet& set, std::uint32_t depth, const Box4& bounds) {
        const auto count = static_cast<std::uint32_t>(std::popcount(set.ranks[0]));
        if (count <= 1) return make_leaf(node, set, depth);
        float extent[kAxes];  // count >= 2: every set has a lowest and a highest rank
        for (int a = 0; a < kAxes; ++a)
            extent[a] = key_[a][by_rank_[a][highest(set.ranks[a])]] - key_[a][by_rank_[a][lowest(set.ranks[a])]];
        const bool coincide = !(std::max(extent[0], std::max(extent[1], extent[2])) > 0.0f);
        SplitChoice best;
        if (!coincide && depth < params_.sah_depth_limit) {
            if (leaf_is_cheaper_than_any_split(set, count, bounds)) return make_leaf(node, set, depth);
            best = count == 2 ? best_split_of_two(set, extent) : best_split(set, count, extent);
            if (params_.leaf_is_cheaper(count, bounds, best.cost)) return make_leaf(node, set, depth);
        } else if (coincide && count <= params_.max_leaf) {
            return make_leaf(node, set, depth);
        }
        if (best.axis < 0) {
            // The median along the widest centroid axis, as the binned builder's fallback:
            // halving keeps the depth bounded.
            best.axis = max_axis({extent[0], extent[1], extent[2]});
            best.position = count / 2;
        }
        split(node, set, depth, best);
    }

    // Whether the node is a leaf by a bound on its splits' cost, without sweeping them: a
    // split's cost, the sum of each side's area times its count, is at least the sum of
    // its primitives' areas, as each lies in its side's box. If the leaf beats that bound
    // it beats the best split, and the sweep would make it a leaf too (same tree). The
    // bound is lowered by kCostBoundSlack, far more than float rounding of the bound's sum
    // and the sweep's costs could move either of them, so that the test never says leaf
    // where the sweep would split. (leaf_is_cheaper only grows with the cost when costs
    // per test are positive and the node's area is finite: with an infinite area a finite
    // bound gives the traversal cost, the sweep's infinite cost NaN, and NaN splits; NaN
    // areas fail the test. Both cases are left to the sweep.)
    bool leaf_is_cheaper_than_any_split(const NodeSet& set, std::uint32_t count, const Box4& bounds) const {
        constexpr float kCostBoundSlack = 1.0f - 1.0f / 65536.0f;
        if (count > params_.max_leaf || !(params_.intersection_cost > 0.0f) || !(half_area(bounds) < kInfinity))
            return false;
        float area_sum = 0.0f;
        for (RankSet rest = set.ranks[0]; rest != 0; rest &= rest - 1) area_sum += area_[by_rank_[0][lowest(rest)]];
        return params_.leaf_is_cheaper(count, bounds, area_sum * kCostBoundSlack);
    }

    // Two primitives have one split whatever the axis, one on each side, at the cost of
    // both their areas: what the sweep finds (its sum's order does not matter), without
    // the sweep. Like the sweep's, the choice is the first usable axis, and a cost that
    // is not below infinity (NaN from a box of zero extent times an infinite one) is none.
    SplitChoice best_split_of_two(const NodeSet& set, const float* extent) const {
        const std::uint8_t p = by_rank_[0][lowest(set.ranks[0])], q = by_rank_[0][highest(set.ranks[0])];
        const float cost = half_area(box_[p]) + half_area(box_[q]);
        for (int a = 0; a < kAxes; ++a) {
            if (extent[a] > 0.0f) return cost < kInfinity ? SplitChoice{a, 1, cost} : SplitChoice{};
        }
        return {};
    }

    // The three axes' sweeps side by side: position i of axis a is the primitive of the
    // i-th lowest rank in set.ranks[a].
    SplitChoice best_split(const NodeSet& set, std::uint32_t count, const float* extent) const {
        // Each axis' order, all three in one loop: a loop's exit is a mispredicted branch.
        std::uint8_t order[kAxes][kSmallSubtreePrims];
        RankSet rest[kAxes] = {set.ranks[0], set.ranks[1], set.ranks[2]};
        for (std::uint32_t i = 0; i < count; ++i) {
            for (int a = 0; a < kAxes; ++a) {
                order[a][i] = by_rank_[a][lowest(rest[a])];
                rest[a] &= rest[a] - 1;
            }
        }
        // All centroids level on an axis: nothing to split by there.
        const vbool4 usable = vfloat4(extent[0], extent[1], extent[2], 0.0f) > vfloat4(0.0f);
        vfloat4 right_cost[kSmallSubtreePrims];  // right_cost[i]: per axis, area * count of [i, count)
        Box4 side[kAxes];
        for (std::uint32_t i = count - 1; i > 0; --i) {
            for (int a = 0; a < kAxes; ++a) side[a].grow(box_[order[a][i]]);
            right_cost[i] = half_areas(side) * vfloat4(static_cast<float>(count - i));
        }
        AxisSweepMinimum best;
        for (Box4& b : side) b = Box4{};
        for (std::uint32_t i = 1; i < count; ++i) {
            for (int a = 0; a < kAxes; ++a) side[a].grow(box_[order[a][i - 1]]);
            best.update(half_areas(side) * vfloat4(static_cast<float>(i)) + right_cost[i], usable, i);
        }
        return best.choice();
    }

    void split(std::uint32_t node, const NodeSet& set, std::uint32_t depth, const SplitChoice& s) {
        // The left child: the s.position lowest ranks on the split axis; on the other axes,
        // the ranks its primitives hold there. The right child is the rest.
        NodeSet left{}, right{};
        Box4 left_bounds, right_bounds;
        RankSet rest = set.ranks[s.axis];
        for (std::uint32_t i = 0; i < s.position; ++i, rest &= rest - 1) {
            const std::uint8_t p = by_rank_[s.axis][lowest(rest)];
            for (int a = 0; a < kAxes; ++a) left.ranks[a] |= RankSet{1} << rank_[a][p];
            left_bounds.grow(box_[p]);
        }
        for (; rest != 0; rest &= rest - 1) right_bounds.grow(box_[by_rank_[s.axis][lowest(rest)]]);
        for (int a = 0; a < kAxes; ++a) right.ranks[a] = set.ranks[a] ^ left.ranks[a];
        const std::uint32_t left_child = out_.make_children(node, left_bounds, right_bounds);
        build_node(left_child, left, depth + 1, left_bounds);
        build_node(left_child + 1, right, depth + 1, right_bounds);
    }

    // Leaves are made in depth-first order, so each takes the next primitives of the
    // subtree's range, in axis 0's order.
    void make_leaf(std::uint32_t node, const NodeSet& set, std::uint32_t depth) {
        const std::uint32_t first = next_leaf_prim_;
        for (RankSet rest = set.ranks[0]; rest != 0; rest &= rest - 1)
            refs_[next_leaf_prim_++] = ref_[by_rank_[0][lowest(rest)]];
        out_.make_leaf(node, first, next_leaf_prim_ - first, depth);
    }

    const BuildParams& params_;
    NodeWriter& out_;
    PrimRef* refs_ = nullptr;
    std::uint32_t next_leaf_prim_ = 0;  // where the next leaf's primitives go in refs_
    PrimRef ref_[kSmallSubtreePrims];
    Box4 box_[kSmallSubtreePrims];
    float area_[kSmallSubtreePrims];  // half_area(box_[p])
    alignas(16) float key_[kAxes][kSmallSubtreePrims];
    std::uint8_t rank_[kAxes][kSmallSubtreePrims];     // rank_[a][p]: primitive p's rank on axis a
    std::uint8_t by_rank_[kAxes][kSmallSubtreePrims];  // by_rank_[a][r]: the primitive of rank r on axis a
};

// Top-down binned SAH over a PrimRef array partitioned in place, down to small subtrees.
class BvhBuilder {
public:
    BvhBuilder(std::vector<PrimRef>& refs, const BvhBuildConfig& config)
        : refs_(refs.data()),
          params_(config),
          cancel_(config.cancel),
          out_(config.traversal_cost, config.intersection_cost),
          small_(params_, out_) {}

    BvhTopology build(std::uint32_t count, const Box4& bounds, const Box4& centroids) {
        reserve_with_huge_pages(out_.topo.nodes, 2 * static_cast<std::size_t>(count) - 1);
        out_.topo.nodes.emplace_back();
        store_box(bounds, out_.topo.nodes[0]);
        stack_.push_back({0, 0, count, 0, bounds, centroids});
        // Cancellation is polled after about this many primitives' worth of work (a node
        // costs about its primitive count, ~6 ns each): a poll every ~0.4 ms, where polling
        // by node count left the first, largest nodes of a big build unpolled for 50 ms.
        constexpr std::uint64_t kCancelPollPrims = 1u << 16;
        std::uint64_t work_since_poll = 0;
        while (!stack_.empty()) {
            const BuildTask task = stack_.back();
            stack_.pop_back();
            work_since_poll += task.end - task.begin;
            if (work_since_poll >= kCancelPollPrims) {
                work_since_poll = 0;
                throw_if_cancelled(cancel_);
            }
            build_node(task);
        }
        BvhTopology& topo = out_.topo;
        topo.mean_leaf_depth = topo.leaves ? out_.leaf_depth_sum / static_cast<double>(topo.leaves) : 0.0;
        topo.sah_cost = out_.sah.cost(topo.nodes[0]);
        return std::move(topo);
    }

private:
    void build_node(const BuildTask& task) {
        const std::uint32_t count = task.end - task.begin;
        if (count <= kSmallSubtreePrims)
            return small_.build(refs_, task.begin, count, task.node, task.depth, task.bounds);
        const bool coincide = centroids_coincide(task.centroids);
        if (coincide || task.depth >= params_.sah_depth_limit) return split(task, median(task));

        const CentroidBinning map(task.centroids, params_.bins_for(count));
        bin_primitives(refs_ + task.begin, count, map, bins_);
        const SplitChoice choice = best_binned_split(bins_, map);
        if (params_.leaf_is_cheaper(count, task.bounds, choice.cost))
            return out_.make_leaf(task.node, task.begin, count, task.depth);
        if (choice.axis < 0) return split(task, median(task));

        const auto split_bin = static_cast<int>(choice.position);
        SplitRanges halves = partition_by_bin(refs_, task.begin, task.end, map, choice.axis, split_bin);
        if (halves.mid == task.begin || halves.mid == task.end) return split(task, median(task));
        for (int b = 0; b < map.bins; ++b)
            (b < split_bin ? halves.left_bounds : halves.right_bounds).grow(bins_.bin_box(choice.axis, b));
        if (halves.mid - task.begin >= kClippedCentroidsMinPrims)
            halves.left_centroids = clipped_centroids(task.centroids, halves.left_bounds);
        if (task.end - halves.mid >= kClippedCentroidsMinPrims)
            halves.right_centroids = clipped_centroids(task.centroids, halves.right_bounds);
        split(task, halves);
    }

    SplitRanges median(const BuildTask& task) { return median_split(refs_, task.begin, task.end, task.centroids); }

    void split(const BuildTask& task, const SplitRanges& halves) {
        const std::uint32_t left = out_.make_children(task.node, halves.left_bounds, halves.right_bounds);
        // Right child pushed first so the left subtree is laid out first (depth-first order).
        const std::uint32_t depth = task.depth + 1;
        stack_.push_back({left + 1, halves.mid, task.end, depth, halves.right_bounds, halves.right_centroids});
        stack_.push_back({left, task.begin, halves.mid, depth, halves.left_bounds, halves.left_centroids});
    }

    PrimRef* refs_;
    const BuildParams params_;
    const std::atomic<bool>* cancel_;
    NodeWriter out_;
    SmallSubtreeBuilder small_;
    std::vector<BuildTask> stack_;
    Bins bins_;
};

// An empty scene still has a root: an empty leaf that every ray misses.
BvhTopology empty_topology() {
    BvhTopology topo;
    BvhNode root{};
    for (int a = 0; a < kAxes; ++a) {
        root.lower[a] = kInfinity;
        root.upper[a] = -kInfinity;
    }
    topo.nodes.push_back(root);
    return topo;
}

// The builder's input: the primitives' references and, gathered as they are added, the
// bounds of their boxes and centroids (which the root needs first).
struct PrimRefArray {
    std::vector<PrimRef> refs;
    Box4 bounds, centroids;

    explicit PrimRefArray(std::size_t count) { reserve_with_huge_pages(refs, count); }
    void add(const BBox& box, std::uint32_t prim) {
        add(vfloat4(box.lower.x, box.lower.y, box.lower.z, 0.0f), vfloat4(box.upper.x, box.upper.y, box.upper.z, 0.0f),
            prim);
    }
    // A box whose lane 3 is 0 in both corners.
    void add(vfloat4 lo, vfloat4 hi, std::uint32_t prim) {
        float corners[8];
        lo.store(corners);
        hi.store(corners + 4);
        PrimRef& ref = refs.emplace_back();
        std::memcpy(&ref, corners, sizeof ref);  // the layout of PrimRef; lane 3 of `hi` is its `zero`
        ref.prim = prim;
        bounds.grow(lo, hi);
        centroids.grow(centroid_of(lo, hi));
    }
};

BvhTopology build_over_refs(PrimRefArray& input, const BvhBuildConfig& config) {
    if (input.refs.empty()) return empty_topology();
    const auto count = static_cast<std::uint32_t>(input.refs.size());
    return BvhBuilder(input.refs, config).build(count, input.bounds, input.centroids);
}

// The leaves' triangles, gathered in leaf order: each leaf's vertices are read through
// its primitive's indices, in no order memory likes, after the build has pushed both out
// of the caches. The indices are prefetched this far ahead and, once there, the vertices
// half as far (conference: 4.6 -> 4.1 ms for the gather with its allocation).
void gather_leaf_triangles(std::span<const Vec3f> vertices, std::span<const std::uint32_t> indices,
                           const std::vector<PrimRef>& refs, std::vector<LeafTriangle>& tris) {
    constexpr std::size_t kIndexLead = 16, kVertexLead = kIndexLead / 2;
    const std::size_t count = refs.size();
    const auto first_index = [&](std::size_t i) { return 3 * static_cast<std::size_t>(refs[i].prim); };
    reserve_with_huge_pages(tris, count);
    for (std::size_t i = 0; i < count; ++i) {
        if (i + kIndexLead < count) prefetch(&indices[first_index(i + kIndexLead)]);
        if (i + kVertexLead < count) {
            const std::size_t k = first_index(i + kVertexLead);
            for (int v = 0; v < 3; ++v) prefetch(&vertices[indices[k + v]]);
        }
        const std::size_t k = first_index(i);
        tris.push_back({vertices[indices[k]], vertices[indices[k + 1]], vertices[indices[k + 2]], refs[i].prim});
    }
}

}  // namespace

BvhTopology build_bvh_topology(std::span<const BBox> prim_boxes, const BvhBuildConfig& config) {
    PrimRefArray input(prim_boxes.size());
    for (std::size_t i = 0; i < prim_boxes.size(); ++i) input.add(prim_boxes[i], static_cast<std::uint32_t>(i));
    BvhTopology topo = build_over_refs(input, config);
    const std::vector<PrimRef>& refs = input.refs;
    topo.prim_order.resize(refs.size());
    for (std::size_t i = 0; i < refs.size(); ++i) topo.prim_order[i] = refs[i].prim;
    return topo;
}

Bvh build_bvh(std::span<const Vec3f> vertices, std::span<const std::uint32_t> indices, const BvhBuildConfig& config) {
    const auto start = std::chrono::steady_clock::now();
    const std::size_t tri_count = indices.size() / 3;
    // Reserved and appended rather than sized: no pass that zeroes the arrays before they
    // are written.
    PrimRefArray input(tri_count);
    const auto vertex = [&](std::size_t k) { return vfloat4::load3(&vertices[indices[k]].x); };
    for (std::size_t i = 0; i < tri_count; ++i) {
        // BBox::grow's min/max, in the same operand order, on whole vertices at once.
        const vfloat4 p0 = vertex(3 * i), p1 = vertex(3 * i + 1), p2 = vertex(3 * i + 2);
        input.add(vmin(vmin(vmin(vfloat4(kInfinity), p0), p1), p2), vmax(vmax(vmax(vfloat4(-kInfinity), p0), p1), p2),
                  static_cast<std::uint32_t>(i));
    }
    BvhTopology topo = build_over_refs(input, config);
    const std::vector<PrimRef>& refs = input.refs;

    Bvh bvh;
    bvh.nodes = std::move(topo.nodes);
    gather_leaf_triangles(vertices, indices, refs, bvh.tris);
    const auto stop = std::chrono::steady_clock::now();

    TreeStats& s = bvh.stats;
    s.tree = "bvh";
    s.seconds = std::chrono::duration<double>(stop - start).count();
    s.nodes = bvh.nodes.size();
    s.leaves = topo.leaves;
    s.tri_refs = tri_count;
    s.bytes = bvh.nodes.size() * sizeof(BvhNode) + bvh.tris.size() * sizeof(LeafTriangle);
    s.max_depth = topo.max_depth;
    s.mean_leaf_depth = topo.mean_leaf_depth;
    s.mean_tris_per_leaf = topo.leaves ? static_cast<double>(tri_count) / static_cast<double>(topo.leaves) : 0.0;
    s.sah_cost = topo.sah_cost;
    return bvh;
}

}  // namespace tandem
