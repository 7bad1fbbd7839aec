#include "bvh_build.h"

#include "../core/ray.h"
#include "../simd/vfloat4.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>

namespace tandem {
namespace {

constexpr int kMaxBins = 64;
constexpr int kAxes = 3;

// One primitive as the builder sees it, laid out like a BvhNode: its box, with the
// primitive's index in the lower corner's spare fourth word. Partitioning moves box and
// index together, so every pass streams through one array instead of gathering boxes
// through a permutation.
struct alignas(32) PrimRef {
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

// A box's area times the primitives in it: a term of the SAH split cost (0 for no primitives).
float area_times_count(const Box4& b, std::uint32_t count) {
    return count ? half_area(b) * static_cast<float>(count) : 0.0f;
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

// Where a range's centroids fall on a grid of equal bins per axis between the range's
// smallest and largest centroid: bin = clamp(int((c - origin) * scale), 0, bins - 1).
struct CentroidBinning {
    float origin[4] = {0.0f, 0.0f, 0.0f, 0.0f};
    float scale[4] = {0.0f, 0.0f, 0.0f, 0.0f};  // 0 on an axis that cannot be binned: all in bin 0
    vfloat4 origin4, scale4, last_bin4;
    int bins = 0;
    bool usable[kAxes] = {false, false, false};

    CentroidBinning(const Box4& centroids, int bin_count) : bins(bin_count) {
        float extent[4];
        centroids.lower.store(origin);
        centroids.extent().store(extent);
        for (int a = 0; a < kAxes; ++a) {
            const float s = static_cast<float>(bins) / extent[a];
            // An axis without extent, or with one so large or so small that the scale is not
            // finite, has no usable bins.
            usable[a] = extent[a] > 0.0f && std::isfinite(extent[a]) && std::isfinite(s);
            if (usable[a]) scale[a] = s;
        }
        origin4 = vfloat4::load(origin);
        scale4 = vfloat4::load(scale);
        last_bin4 = vfloat4(static_cast<float>(bins - 1));
    }

    // The bin coordinate clamped in float: converting NaN or an out-of-range float to int
    // is undefined. vmax(x, 0) maps NaN to 0.
    vfloat4 bin_coordinates(vfloat4 centroid) const {
        return vmin(vmax((centroid - origin4) * scale4, vfloat4(0.0f)), last_bin4);
    }
    // Whether a centroid's bin on `axis` is below `bin`, without converting to int: for a
    // clamped coordinate x >= 0, int(x) < bin exactly when x < bin; NaN clamps to bin 0.
    bool below(float centroid, int axis, int bin) const {
        return !((centroid - origin[axis]) * scale[axis] >= static_cast<float>(bin));
    }
};

struct Bins {
    Box4 box[kAxes][kMaxBins];
    std::uint32_t count[kAxes][kMaxBins];
};

// One pass over the range: every primitive's box grows its centroid's bin on each axis.
// The bin numbers of a block of primitives are computed first and the bins grown after:
// with the addresses known early, a bin grown by consecutive primitives (the common case
// in a coherent mesh) forwards from the store to the next load, where computing each
// address just before its load made the CPU mispredict the dependence (2.6x slower).
void bin_primitives(const PrimRef* refs, std::uint32_t count, const CentroidBinning& map, Bins& bins) {
    for (int a = 0; a < kAxes; ++a) {
        for (int b = 0; b < map.bins; ++b) {
            bins.box[a][b] = Box4{};
            bins.count[a][b] = 0;
        }
    }
    constexpr std::uint32_t kBlock = 64;  // 1 KiB of bin numbers: stays in L1 beside the bins
    std::int32_t bin[kBlock][4];
    for (std::uint32_t start = 0; start < count; start += kBlock) {
        const PrimRef* block = refs + start;
        const std::uint32_t size = std::min(kBlock, count - start);
        for (std::uint32_t k = 0; k < size; ++k)
            store_truncated(map.bin_coordinates(centroid_of(lower_of(block[k]), upper_of(block[k]))), bin[k]);
        for (std::uint32_t k = 0; k < size; ++k) {
            const vfloat4 lo = lower_of(block[k]), hi = upper_of(block[k]);
            for (int a = 0; a < kAxes; ++a) {
                bins.box[a][bin[k][a]].grow(lo, hi);
                ++bins.count[a][bin[k][a]];
            }
        }
    }
}

struct SplitChoice {
    int axis = -1;
    int bin = 0;  // primitives in bins [0, bin) go left
    float cost = kInfinity;  // area-weighted primitive counts; constant factors are the caller's
};

// Sweeps the bins of every usable axis and returns the split with the lowest SAH cost.
SplitChoice best_binned_split(const Bins& bins, const CentroidBinning& map) {
    SplitChoice best;
    const int n = map.bins;
    for (int axis = 0; axis < kAxes; ++axis) {
        if (!map.usable[axis]) continue;
        float right_cost[kMaxBins];  // right_cost[b]: area * count of bins [b, n)
        Box4 acc;
        std::uint32_t count = 0;
        for (int b = n - 1; b > 0; --b) {
            acc.grow(bins.box[axis][b]);
            count += bins.count[axis][b];
            right_cost[b] = area_times_count(acc, count);
        }
        acc = Box4{};
        count = 0;
        for (int b = 1; b < n; ++b) {
            acc.grow(bins.box[axis][b - 1]);
            count += bins.count[axis][b - 1];
            const float cost = area_times_count(acc, count) + right_cost[b];
            if (cost < best.cost) best = {axis, b, cost};
        }
    }
    return best;
}

// Nodes of up to this many primitives are split by an exact SAH sweep over every split
// position instead of by bins. Most nodes are this small (on conference 192K of the 222K
// nodes that get a split evaluated have at most 16 primitives), and for them sorting a few
// centroids costs less than clearing and sweeping 3 x 32 bins; the sweep also sees every
// split the bins see, so its choice is never worse.
constexpr std::uint32_t kExactSweepMaxPrims = 16;

// A small range gathered into local arrays, with its exact best split.
struct SmallRange {
    std::uint32_t count = 0;
    Box4 box[kExactSweepMaxPrims];
    float centroid[kAxes][kExactSweepMaxPrims];
    std::uint8_t order[kAxes][kExactSweepMaxPrims];  // per axis: local indices by centroid
    int axis = -1;                                   // the best split: the first left_count of
    std::uint32_t left_count = 0;                    // order[axis] go left,
    float cost = kInfinity;                          // at this area-weighted cost
};

// Stable insertion sort of the local indices by one axis' centroids (a few elements).
void sort_by_centroid(SmallRange& r, int axis) {
    std::uint8_t* order = r.order[axis];
    const float* key = r.centroid[axis];
    for (std::uint32_t i = 0; i < r.count; ++i) {
        const std::uint8_t item = static_cast<std::uint8_t>(i);
        std::uint32_t j = i;
        for (; j > 0 && key[order[j - 1]] > key[item]; --j) order[j] = order[j - 1];
        order[j] = item;
    }
}

// Gathers [refs, refs + count) and finds the split with the lowest SAH cost among all
// positions in each usable axis' centroid order.
void best_exact_split(const PrimRef* refs, std::uint32_t count, const Box4& centroids, SmallRange& r) {
    r.count = count;
    r.axis = -1;
    r.left_count = 0;
    r.cost = kInfinity;
    for (std::uint32_t i = 0; i < count; ++i) {
        const vfloat4 lo = lower_of(refs[i]), hi = upper_of(refs[i]);
        r.box[i] = {lo, hi};
        float c[4];
        centroid_of(lo, hi).store(c);
        for (int a = 0; a < kAxes; ++a) r.centroid[a][i] = c[a];
    }
    float extent[4];
    centroids.extent().store(extent);
    for (int axis = 0; axis < kAxes; ++axis) {
        if (!(extent[axis] > 0.0f)) continue;  // all centroids level: no order to split by
        sort_by_centroid(r, axis);
        const std::uint8_t* order = r.order[axis];
        float right_cost[kExactSweepMaxPrims];  // right_cost[i]: area * count of [i, count)
        Box4 acc;
        for (std::uint32_t i = count - 1; i > 0; --i) {
            acc.grow(r.box[order[i]]);
            right_cost[i] = area_times_count(acc, count - i);
        }
        acc = Box4{};
        for (std::uint32_t i = 1; i < count; ++i) {
            acc.grow(r.box[order[i - 1]]);
            const float cost = area_times_count(acc, i) + right_cost[i];
            if (cost < r.cost) {
                r.axis = axis;
                r.left_count = i;
                r.cost = cost;
            }
        }
    }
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

// Partitions [begin, end) in place so that the primitives whose centroid's bin on `axis`
// is below `bin` come first; the centroid bounds of both sides come along. (The child
// boxes are the bins' and are filled in by the caller.)
SplitRanges partition_by_bin(PrimRef* refs, std::uint32_t begin, std::uint32_t end, const CentroidBinning& map,
                             int axis, int bin) {
    SplitRanges out{};
    out.left_centroids = Box4{};
    out.right_centroids = Box4{};
    std::uint32_t i = begin, j = end;
    const auto goes_left = [&](const PrimRef& r) {
        return map.below(r.lower[axis] * 0.5f + r.upper[axis] * 0.5f, axis, bin);
    };
    while (true) {
        while (i < j && goes_left(refs[i])) {
            out.left_centroids.grow(centroid_of(lower_of(refs[i]), upper_of(refs[i])));
            ++i;
        }
        while (i < j && !goes_left(refs[j - 1])) {
            --j;
            out.right_centroids.grow(centroid_of(lower_of(refs[j]), upper_of(refs[j])));
        }
        if (i == j) break;
        // refs[i] goes right and refs[j - 1] left: swap them, and each side grows by its new one.
        --j;
        std::swap(refs[i], refs[j]);
        out.left_centroids.grow(centroid_of(lower_of(refs[i]), upper_of(refs[i])));
        out.right_centroids.grow(centroid_of(lower_of(refs[j]), upper_of(refs[j])));
        ++i;
    }
    out.mid = i;
    return out;
}

// Reorders [refs, refs + r.count) by the chosen axis' centroid order; the first
// r.left_count go left.
SplitRanges split_small_range(PrimRef* refs, std::uint32_t begin, const SmallRange& r) {
    PrimRef gathered[kExactSweepMaxPrims];
    std::copy(refs + begin, refs + begin + r.count, gathered);
    SplitRanges out{};
    out.mid = begin + r.left_count;
    const std::uint8_t* order = r.order[r.axis];
    for (std::uint32_t k = 0; k < r.count; ++k) {
        const std::uint32_t i = order[k];
        refs[begin + k] = gathered[i];
        const bool left = k < r.left_count;
        (left ? out.left_bounds : out.right_bounds).grow(r.box[i]);
        (left ? out.left_centroids : out.right_centroids).grow(centroid_of(r.box[i].lower, r.box[i].upper));
    }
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

// Top-down binned SAH over a PrimRef array, partitioned in place; nodes go straight into
// the flattened depth-first layout (children adjacent, the left subtree first).
class BvhBuilder {
public:
    BvhBuilder(std::vector<PrimRef>& refs, const BvhBuildConfig& config)
        : refs_(refs.data()),
          config_(config),
          bins_(std::clamp(config.bins, 2, kMaxBins)),
          max_leaf_(std::clamp<std::uint32_t>(config.max_leaf_size, 1, kMaxLeafTriangles)) {}

    BvhTopology build(std::uint32_t count, const Box4& bounds, const Box4& centroids) {
        topo_.nodes.reserve(2 * static_cast<std::size_t>(count) - 1);
        topo_.nodes.push_back({});
        store_box(bounds, topo_.nodes[0]);
        stack_.push_back({0, 0, count, 0, bounds, centroids});
        // Cancellation is polled every this many nodes: often enough to stop a multi-second
        // build within milliseconds, rarely enough to cost nothing.
        constexpr std::uint32_t kCancelPollNodes = 1024;
        std::uint32_t until_poll = kCancelPollNodes;
        while (!stack_.empty()) {
            if (--until_poll == 0) {
                until_poll = kCancelPollNodes;
                throw_if_cancelled(config_.cancel);
            }
            const BuildTask task = stack_.back();
            stack_.pop_back();
            build_node(task);
        }
        topo_.mean_leaf_depth = topo_.leaves ? leaf_depth_sum_ / static_cast<double>(topo_.leaves) : 0.0;
        return std::move(topo_);
    }

private:
    void build_node(const BuildTask& task) {
        const std::uint32_t count = task.end - task.begin;
        if (count <= 1) return make_leaf(task);
        const bool coincide = centroids_coincide(task.centroids);
        if (coincide || task.depth >= config_.sah_depth_limit) {
            if (coincide && count <= max_leaf_) return make_leaf(task);
            return split(task, median_split(refs_, task.begin, task.end, task.centroids));
        }

        if (count <= kExactSweepMaxPrims) return build_small_node(task);
        const CentroidBinning map(task.centroids, bins_);
        bin_primitives(refs_ + task.begin, count, map, scratch_);
        const SplitChoice choice = best_binned_split(scratch_, map);
        if (leaf_is_cheaper(task, choice.cost)) return make_leaf(task);
        if (choice.axis < 0) return split(task, median_split(refs_, task.begin, task.end, task.centroids));

        SplitRanges halves = partition_by_bin(refs_, task.begin, task.end, map, choice.axis, choice.bin);
        if (halves.mid == task.begin || halves.mid == task.end)
            return split(task, median_split(refs_, task.begin, task.end, task.centroids));
        for (int b = 0; b < map.bins; ++b)
            (b < choice.bin ? halves.left_bounds : halves.right_bounds).grow(scratch_.box[choice.axis][b]);
        split(task, halves);
    }

    void build_small_node(const BuildTask& task) {
        best_exact_split(refs_ + task.begin, task.end - task.begin, task.centroids, small_);
        if (leaf_is_cheaper(task, small_.cost)) return make_leaf(task);
        if (small_.axis < 0) return split(task, median_split(refs_, task.begin, task.end, task.centroids));
        split(task, split_small_range(refs_, task.begin, small_));
    }

    // The SAH termination test: a leaf of at most max_leaf_ primitives when testing them all
    // costs no more than traversing the best split (area-weighted cost `split_area_cost`).
    bool leaf_is_cheaper(const BuildTask& task, float split_area_cost) const {
        const std::uint32_t count = task.end - task.begin;
        if (count > max_leaf_) return false;
        const float node_area = half_area(task.bounds);
        const float leaf_cost = config_.intersection_cost * static_cast<float>(count);
        const float split_cost = node_area > 0.0f
                                     ? config_.traversal_cost + config_.intersection_cost * split_area_cost / node_area
                                     : kInfinity;
        return leaf_cost <= split_cost;
    }

    void make_leaf(const BuildTask& task) {
        BvhNode& node = topo_.nodes[task.node];
        node.first = task.begin;
        node.count = task.end - task.begin;
        ++topo_.leaves;
        leaf_depth_sum_ += task.depth;
        topo_.max_depth = std::max(topo_.max_depth, task.depth);
    }

    void split(const BuildTask& task, const SplitRanges& halves) {
        const auto left = static_cast<std::uint32_t>(topo_.nodes.size());
        topo_.nodes.push_back({});
        topo_.nodes.push_back({});
        store_box(halves.left_bounds, topo_.nodes[left]);
        store_box(halves.right_bounds, topo_.nodes[left + 1]);
        BvhNode& node = topo_.nodes[task.node];
        node.first = left;
        node.count = 0;
        // Right child pushed first so the left subtree is laid out first (depth-first order).
        const std::uint32_t depth = task.depth + 1;
        stack_.push_back({left + 1, halves.mid, task.end, depth, halves.right_bounds, halves.right_centroids});
        stack_.push_back({left, task.begin, halves.mid, depth, halves.left_bounds, halves.left_centroids});
    }

    PrimRef* refs_;
    const BvhBuildConfig& config_;
    const int bins_;
    const std::uint32_t max_leaf_;
    BvhTopology topo_;
    std::vector<BuildTask> stack_;
    Bins scratch_;
    SmallRange small_;
    double leaf_depth_sum_ = 0.0;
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

BvhTopology build_over_refs(std::vector<PrimRef>& refs, const BvhBuildConfig& config) {
    if (refs.empty()) return empty_topology();
    Box4 bounds, centroids;
    bounds_of(refs.data(), 0, static_cast<std::uint32_t>(refs.size()), bounds, centroids);
    return BvhBuilder(refs, config).build(static_cast<std::uint32_t>(refs.size()), bounds, centroids);
}

PrimRef prim_ref(const BBox& box, std::uint32_t prim) {
    return {{box.lower.x, box.lower.y, box.lower.z}, prim, {box.upper.x, box.upper.y, box.upper.z}};
}

double half_area_in_double(const BvhNode& node) {
    double e[3];
    for (int a = 0; a < 3; ++a) e[a] = std::max(0.0, static_cast<double>(node.upper[a]) - node.lower[a]);
    return e[0] * e[1] + e[1] * e[2] + e[2] * e[0];
}

}  // namespace

double bvh_sah_cost(std::span<const BvhNode> nodes, float traversal_cost, float intersection_cost) {
    if (nodes.empty() || nodes[0].bounds().empty()) return 0.0;
    const double root_area = half_area_in_double(nodes[0]);
    double cost = 0.0;
    for (const BvhNode& node : nodes) {
        // Children lie inside their parent, so a root without area has none below it either.
        const double weight = root_area > 0.0 ? half_area_in_double(node) / root_area : 1.0;
        cost += weight * (node.is_leaf() ? intersection_cost * node.count : traversal_cost);
    }
    return cost;
}

BvhTopology build_bvh_topology(std::span<const BBox> prim_boxes, const BvhBuildConfig& config) {
    std::vector<PrimRef> refs(prim_boxes.size());
    for (std::size_t i = 0; i < prim_boxes.size(); ++i) refs[i] = prim_ref(prim_boxes[i], static_cast<std::uint32_t>(i));
    BvhTopology topo = build_over_refs(refs, config);
    topo.prim_order.resize(refs.size());
    for (std::size_t i = 0; i < refs.size(); ++i) topo.prim_order[i] = refs[i].prim;
    return topo;
}

Bvh build_bvh(std::span<const Vec3f> vertices, std::span<const std::uint32_t> indices, const BvhBuildConfig& config) {
    const auto start = std::chrono::steady_clock::now();
    const std::size_t tri_count = indices.size() / 3;
    std::vector<PrimRef> refs(tri_count);
    for (std::size_t i = 0; i < tri_count; ++i) {
        BBox box;
        box.grow(vertices[indices[3 * i + 0]]);
        box.grow(vertices[indices[3 * i + 1]]);
        box.grow(vertices[indices[3 * i + 2]]);
        refs[i] = prim_ref(box, static_cast<std::uint32_t>(i));
    }
    BvhTopology topo = build_over_refs(refs, config);

    Bvh bvh;
    bvh.nodes = std::move(topo.nodes);
    bvh.tris.resize(tri_count);
    for (std::size_t i = 0; i < tri_count; ++i) {
        const std::uint32_t p = refs[i].prim;
        const std::size_t k = 3 * static_cast<std::size_t>(p);
        bvh.tris[i] = {vertices[indices[k]], vertices[indices[k + 1]], vertices[indices[k + 2]], p};
    }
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
    s.sah_cost = bvh_sah_cost(bvh.nodes, config.traversal_cost, config.intersection_cost);
    return bvh;
}

}  // namespace tandem
