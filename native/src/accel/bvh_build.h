// Top-down binned-SAH BVH builder (Wald 2007, "On fast construction of SAH-based
// bounding volume hierarchies"). The builder only sees primitive boxes and returns the
// node array plus a permutation of the primitives; the caller gathers triangle data.
// One array of primitive references (box and index, 32 bytes) is binned on centroids and
// partitioned in place, nodes go straight into the flattened depth-first layout, and
// subtrees of up to 16 primitives are built by exact SAH sweeps instead of bins (see
// bvh_build.cpp). One thread; the output depends only on the input.
#pragma once

#include <atomic>
#include <cstdint>
#include <stdexcept>
#include <span>
#include <vector>

#include "../core/bbox.h"
#include "../core/vec.h"
#include "build_cancel.h"
#include "bvh_node.h"

namespace tandem {

struct BvhBuildConfig {
    // 32 bins: past ~16 the SAH quality gain is below 1 %, and 32 keeps the bin arrays in L1.
    // A range of fewer than 4 * bins primitives gets one bin per 4 of them (at least 8).
    int bins = 32;
    // SAH costs relative to one triangle test. A box test of two children costs about as
    // much as one watertight triangle test in our kernels.
    float traversal_cost = 1.0f;
    float intersection_cost = 1.0f;
    // Leaves hold at most this many triangles: keeps the leaf loop short for single rays
    // and matches a 2x4 SIMD triangle loop later.
    std::uint32_t max_leaf_size = 8;
    // Past this depth the builder switches to median splits, which halve the range and so
    // bound the final depth by this + log2(N) (the traversal stack is sized for it).
    std::uint32_t sah_depth_limit = 48;
    // Polled during the build; when it becomes true the build throws BuildCancelled.
    const std::atomic<bool>* cancel = nullptr;
};

struct BvhTopology {
    std::vector<BvhNode> nodes;
    std::vector<std::uint32_t> prim_order;  // leaf ranges index into this permutation
    std::uint32_t max_depth = 0;
    double mean_leaf_depth = 0.0;
    std::uint64_t leaves = 0;
    // The tree's SAH cost: traversal_cost per interior node and intersection_cost per leaf
    // triangle, each weighted by its box's surface area relative to the root's (the
    // probability that a random ray through the root visits it). Areas are taken in double
    // so that boxes spanning most of the float range neither overflow nor give NaN; a root
    // without area (every triangle on one point or line) weights every node by 1.
    double sah_cost = 0.0;
};

BvhTopology build_bvh_topology(std::span<const BBox> prim_boxes, const BvhBuildConfig& config = {});

// Builds the full BVH over an indexed triangle mesh: boxes, topology, and the gathered
// leaf triangles. Records the build time and sizes in Bvh::stats.
Bvh build_bvh(std::span<const Vec3f> vertices, std::span<const std::uint32_t> indices,
              const BvhBuildConfig& config = {});

// Upper bound on BvhBuildConfig::max_leaf_size: kernels keep per-leaf scratch on the stack.
constexpr std::uint32_t kMaxLeafTriangles = 32;

// Deepest possible tree for a given primitive count under `config` (sizes traversal stacks).
constexpr std::uint32_t kBvhMaxDepth = 48 + 33;

}  // namespace tandem
