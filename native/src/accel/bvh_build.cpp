#include "bvh_build.h"

#include "../core/ray.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numeric>

namespace tandem {
namespace {

constexpr int kMaxBins = 64;

struct BuildTask {
    std::uint32_t node;
    std::uint32_t begin, end;
    std::uint32_t depth;
};

struct SplitChoice {
    int axis = -1;
    int bin = 0;       // primitives in bins [0, bin) go left
    float cost = kInfinity;
};

struct RangeBounds {
    BBox boxes;
    BBox centroids;
};

RangeBounds bounds_of(std::span<const BBox> boxes, std::span<const Vec3f> centers,
                      const std::uint32_t* order, std::uint32_t begin, std::uint32_t end) {
    RangeBounds r;
    for (std::uint32_t i = begin; i < end; ++i) {
        r.boxes.grow(boxes[order[i]]);
        r.centroids.grow(centers[order[i]]);
    }
    return r;
}

int bin_of(float c, float lo, float scale, int bins) {
    const float b = (c - lo) * scale;
    // Clamp in float first: converting NaN or an out-of-range float to int is undefined.
    if (!(b > 0.0f)) return 0;
    if (b >= static_cast<float>(bins - 1)) return bins - 1;
    return static_cast<int>(b);
}

// Sweeps the bins of every axis and returns the split with the lowest SAH cost
// (area-weighted primitive counts; constant factors are applied by the caller).
SplitChoice best_binned_split(std::span<const BBox> boxes, std::span<const Vec3f> centers,
                              const std::uint32_t* order, std::uint32_t begin, std::uint32_t end,
                              const BBox& centroid_box, int bins) {
    SplitChoice best;
    const Vec3f extent = centroid_box.extent();
    for (int axis = 0; axis < 3; ++axis) {
        if (!(extent[axis] > 0.0f)) continue;
        std::array<BBox, kMaxBins> bin_box{};
        std::array<std::uint32_t, kMaxBins> bin_count{};
        const float lo = centroid_box.lower[axis];
        const float scale = static_cast<float>(bins) / extent[axis];
        if (!std::isfinite(scale) || !std::isfinite(extent[axis])) continue;
        for (std::uint32_t i = begin; i < end; ++i) {
            const std::uint32_t p = order[i];
            const int b = bin_of(centers[p][axis], lo, scale, bins);
            bin_box[b].grow(boxes[p]);
            ++bin_count[b];
        }
        // right_cost[b] = area * count of bins [b, bins)
        std::array<float, kMaxBins> right_cost{};
        BBox acc;
        std::uint32_t count = 0;
        for (int b = bins - 1; b > 0; --b) {
            acc.grow(bin_box[b]);
            count += bin_count[b];
            right_cost[b] = acc.half_area() * static_cast<float>(count);
        }
        acc = BBox{};
        count = 0;
        for (int b = 1; b < bins; ++b) {
            acc.grow(bin_box[b - 1]);
            count += bin_count[b - 1];
            const float cost = acc.half_area() * static_cast<float>(count) + right_cost[b];
            if (cost < best.cost) best = {axis, b, cost};
        }
    }
    return best;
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
    const int bins = std::clamp(config.bins, 2, kMaxBins);
    const std::uint32_t max_leaf = std::clamp<std::uint32_t>(config.max_leaf_size, 1, kMaxLeafTriangles);
    const auto n = static_cast<std::uint32_t>(prim_boxes.size());
    BvhTopology topo;
    topo.prim_order.resize(n);
    std::iota(topo.prim_order.begin(), topo.prim_order.end(), 0u);

    std::vector<Vec3f> centers(n);
    // lower/2 + upper/2 cannot overflow, unlike (lower + upper)/2.
    for (std::uint32_t i = 0; i < n; ++i) centers[i] = prim_boxes[i].lower * 0.5f + prim_boxes[i].upper * 0.5f;

    topo.nodes.reserve(n > 0 ? 2 * n : 1);
    topo.nodes.push_back({});
    if (n == 0) {
        // An empty scene still has a root: an empty leaf that every ray misses.
        BvhNode& root = topo.nodes[0];
        for (int a = 0; a < 3; ++a) {
            root.lower[a] = kInfinity;
            root.upper[a] = -kInfinity;
        }
        root.first = 0;
        root.count = 0;
        return topo;
    }

    std::uint32_t* order = topo.prim_order.data();
    std::vector<BuildTask> stack{{0, 0, n, 0}};
    double leaf_depth_sum = 0.0;

    // Cancellation is polled every this many nodes: often enough to stop a multi-second
    // build within milliseconds, rarely enough to cost nothing.
    constexpr std::uint32_t kCancelPollNodes = 1024;
    std::uint32_t until_poll = kCancelPollNodes;
    while (!stack.empty()) {
        if (--until_poll == 0) {
            until_poll = kCancelPollNodes;
            if (config.cancel && config.cancel->load(std::memory_order_relaxed)) throw BuildCancelled();
        }
        const BuildTask task = stack.back();
        stack.pop_back();
        const RangeBounds rb = bounds_of(prim_boxes, centers, order, task.begin, task.end);
        const std::uint32_t count = task.end - task.begin;
        {
            BvhNode& node = topo.nodes[task.node];
            for (int a = 0; a < 3; ++a) {
                node.lower[a] = rb.boxes.lower[a];
                node.upper[a] = rb.boxes.upper[a];
            }
        }

        const bool centroids_coincide = !(rb.centroids.extent()[max_axis(rb.centroids.extent())] > 0.0f);
        std::uint32_t mid = task.begin;
        bool make_leaf = count <= 1;

        if (!make_leaf && task.depth < config.sah_depth_limit && !centroids_coincide) {
            const SplitChoice split =
                best_binned_split(prim_boxes, centers, order, task.begin, task.end, rb.centroids, bins);
            const float node_area = rb.boxes.half_area();
            const float leaf_cost = config.intersection_cost * static_cast<float>(count);
            const float split_cost = node_area > 0.0f
                                         ? config.traversal_cost + config.intersection_cost * split.cost / node_area
                                         : kInfinity;
            if (count <= max_leaf && leaf_cost <= split_cost) {
                make_leaf = true;
            } else if (split.axis >= 0) {
                const float lo = rb.centroids.lower[split.axis];
                const float scale = static_cast<float>(bins) / rb.centroids.extent()[split.axis];
                const int axis = split.axis;
                const int split_bin = split.bin;
                std::uint32_t* it = std::partition(order + task.begin, order + task.end, [&](std::uint32_t p) {
                    return bin_of(centers[p][axis], lo, scale, bins) < split_bin;
                });
                mid = static_cast<std::uint32_t>(it - order);
            }
        } else if (!make_leaf && centroids_coincide && count <= max_leaf) {
            make_leaf = true;
        }

        if (!make_leaf && (mid == task.begin || mid == task.end)) {
            // No usable SAH split (coincident centroids, depth limit, or every primitive in
            // one bin): split the range at its median along the widest centroid axis. This
            // always halves the range, so the build terminates with a bounded depth.
            const int axis = max_axis(rb.centroids.extent());
            mid = task.begin + count / 2;
            std::nth_element(order + task.begin, order + mid, order + task.end,
                             [&](std::uint32_t a, std::uint32_t b) { return centers[a][axis] < centers[b][axis]; });
        }

        if (make_leaf) {
            BvhNode& node = topo.nodes[task.node];
            node.first = task.begin;
            node.count = count;
            ++topo.leaves;
            leaf_depth_sum += task.depth;
            topo.max_depth = std::max(topo.max_depth, task.depth);
            continue;
        }

        const auto left = static_cast<std::uint32_t>(topo.nodes.size());
        topo.nodes.push_back({});
        topo.nodes.push_back({});
        BvhNode& node = topo.nodes[task.node];
        node.first = left;
        node.count = 0;
        // Right child pushed first so the left subtree is laid out first (depth-first order).
        stack.push_back({left + 1, mid, task.end, task.depth + 1});
        stack.push_back({left, task.begin, mid, task.depth + 1});
    }
    topo.mean_leaf_depth = topo.leaves ? leaf_depth_sum / static_cast<double>(topo.leaves) : 0.0;
    return topo;
}

Bvh build_bvh(std::span<const Vec3f> vertices, std::span<const std::uint32_t> indices, const BvhBuildConfig& config) {
    const auto start = std::chrono::steady_clock::now();
    const std::size_t tri_count = indices.size() / 3;
    std::vector<BBox> boxes(tri_count);
    for (std::size_t i = 0; i < tri_count; ++i) {
        boxes[i].grow(vertices[indices[3 * i + 0]]);
        boxes[i].grow(vertices[indices[3 * i + 1]]);
        boxes[i].grow(vertices[indices[3 * i + 2]]);
    }
    BvhTopology topo = build_bvh_topology(boxes, config);

    Bvh bvh;
    bvh.nodes = std::move(topo.nodes);
    bvh.tris.resize(tri_count);
    for (std::size_t i = 0; i < tri_count; ++i) {
        const std::uint32_t p = topo.prim_order[i];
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
