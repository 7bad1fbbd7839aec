#include "kd_build.h"

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cstring>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <utility>
#include <vector>

#include "../core/bbox.h"
#include "../core/parallel.h"
#include "../core/ray.h"

namespace tandem {
namespace {

// ---------------------------------------------------------------------------------------
// Events

// Order of the event types at one position (Wald & Havran): ends before planars before
// starts, so the sweep has removed a triangle from the right side before it evaluates the
// plane at that position, and adds it to the left side only after.
enum EventType : std::uint32_t { kEnd = 0, kPlanar = 1, kStart = 2 };

// Triangle indices take the low 30 bits of an event code (kKdMaxIndex), the type the top 2.
constexpr std::uint32_t kTypeShift = 30;
constexpr std::uint32_t kTriMask = (1u << kTypeShift) - 1;

// One bound of a triangle's box (clipped to the node) on one axis. The axis is implicit:
// a node keeps one sorted list per axis, stored one after the other.
struct Event {
    float pos;
    std::uint32_t code;  // type << 30 | triangle

    static Event make(float pos, EventType type, std::uint32_t tri) {
        // + 0.0f turns -0 into +0, so equal positions have equal bits and sort as one group.
        return {pos + 0.0f, (static_cast<std::uint32_t>(type) << kTypeShift) | tri};
    }
    std::uint32_t tri() const { return code & kTriMask; }
    EventType type() const { return static_cast<EventType>(code >> kTypeShift); }
};
static_assert(sizeof(Event) == 8, "events are 8 bytes: position and type|triangle");

// Event order: by position, then type. Triangles of equal (position, type) may come in
// any order; nothing depends on it. A function object, so sort and merge inline it.
struct EventLess {
    bool operator()(const Event& a, const Event& b) const {
        return a.pos < b.pos || (a.pos == b.pos && a.type() < b.type());
    }
};

// Radix sort key of that order: float bits made monotonic as unsigned (negative floats
// flipped entirely, positive ones get the sign bit), then the type. 34 bits.
inline std::uint64_t radix_key(const Event& e) {
    const auto bits = std::bit_cast<std::uint32_t>(e.pos);
    const std::uint32_t ordered = (bits & 0x80000000u) ? ~bits : (bits | 0x80000000u);
    return (std::uint64_t{ordered} << 2) | e.type();
}

// Below this size std::sort beats the radix sort's fixed cost (clearing 8K buckets).
constexpr std::size_t kRadixSortMinimum = 512;

// Sorts `events` by EventLess: LSD radix sort in three passes of 11, 11 and 12 bits for
// large lists (the root's 6N events, big straddler sets), std::sort otherwise.
void sort_events(std::vector<Event>& events, std::vector<Event>& scratch) {
    // New events come in the order of the parent's sorted lists and are often sorted already.
    if (std::is_sorted(events.begin(), events.end(), EventLess{})) return;
    if (events.size() < kRadixSortMinimum) {
        std::sort(events.begin(), events.end(), EventLess{});
        return;
    }
    scratch.resize(events.size());
    constexpr int kShift[3] = {0, 11, 22};
    constexpr int kBits[3] = {11, 11, 12};
    std::vector<std::uint32_t> bucket(std::size_t{1} << 12);
    Event* from = events.data();
    Event* to = scratch.data();
    for (int pass = 0; pass < 3; ++pass) {
        const std::uint64_t mask = (std::uint64_t{1} << kBits[pass]) - 1;
        std::fill(bucket.begin(), bucket.end(), 0u);
        for (std::size_t i = 0; i < events.size(); ++i) ++bucket[(radix_key(from[i]) >> kShift[pass]) & mask];
        std::uint32_t offset = 0;
        for (std::uint32_t& b : bucket) offset += std::exchange(b, offset);
        for (std::size_t i = 0; i < events.size(); ++i)
            to[bucket[(radix_key(from[i]) >> kShift[pass]) & mask]++] = from[i];
        std::swap(from, to);
    }
    events.swap(scratch);  // three passes: the result is in the scratch buffer
}

using AxisCounts = std::array<std::uint32_t, 3>;

// Appends the events of one box on one axis: a planar event if the box is flat there.
inline void push_events(std::vector<Event>& out, const BBox& box, int axis, std::uint32_t tri) {
    const float lo = box.lower[axis];
    const float hi = box.upper[axis];
    if (lo == hi) {
        out.push_back(Event::make(lo, kPlanar, tri));
    } else {
        out.push_back(Event::make(lo, kStart, tri));
        out.push_back(Event::make(hi, kEnd, tri));
    }
}

// ---------------------------------------------------------------------------------------
// Float helpers

// Neighbouring floats of a finite x (the planes just below and above an event). Adding
// +0 turns -0 into +0, whose successor is the smallest positive float.
inline float next_up(float x) {
    const auto bits = std::bit_cast<std::int32_t>(x + 0.0f);
    return std::bit_cast<float>(bits >= 0 ? bits + 1 : bits - 1);
}
inline float next_down(float x) { return -next_up(-x); }

inline BBox intersect(const BBox& a, const BBox& b) { return {vmax(a.lower, b.lower), vmin(a.upper, b.upper)}; }

// Half the surface area in double: float products of tiny extents underflow to zero.
inline double surface_area(const BBox& b) {
    const double dx = static_cast<double>(b.upper.x) - b.lower.x;
    const double dy = static_cast<double>(b.upper.y) - b.lower.y;
    const double dz = static_cast<double>(b.upper.z) - b.lower.z;
    return dx * dy + dy * dz + dz * dx;
}

inline BBox triangle_box(const LeafTriangle& t) {
    BBox b;
    b.grow(t.p0);
    b.grow(t.p1);
    b.grow(t.p2);
    return b;
}

// ---------------------------------------------------------------------------------------
// Clipping ("perfect splits"): the exact bounds of triangle ∩ child box.

struct DVec3 {
    double v[3];
};

// A triangle clipped by the 6 box planes and the split plane has at most 3 + 7 vertices.
struct ClipPolygon {
    std::array<DVec3, 10> vertex;
    int count = 0;
};

// Sutherland–Hodgman against the half-space v[axis] <= plane (keep_below) or >= plane,
// from `in` into `out`. Crossing points get exactly `plane` on the clip axis, so a
// triangle that reaches the plane still does after clipping.
void clip_half_space(const ClipPolygon& in, int axis, double plane, bool keep_below, ClipPolygon& out) {
    out.count = 0;
    if (in.count == 0) return;
    auto inside = [&](const DVec3& p) { return keep_below ? p.v[axis] <= plane : p.v[axis] >= plane; };
    const DVec3* a = &in.vertex[in.count - 1];
    bool a_in = inside(*a);
    for (int i = 0; i < in.count; ++i) {
        const DVec3& b = in.vertex[i];
        const bool b_in = inside(b);
        if (a_in != b_in) {
            const double t = (plane - a->v[axis]) / (b.v[axis] - a->v[axis]);
            DVec3& cross = out.vertex[out.count++];
            for (int k = 0; k < 3; ++k) cross.v[k] = a->v[k] + t * (b.v[k] - a->v[k]);
            cross.v[axis] = plane;
        }
        if (b_in) out.vertex[out.count++] = b;
        a = &b;
        a_in = b_in;
    }
}

// A box with double-precision planes (a node box, or a child box grown by the clip error).
struct ClipBox {
    double lower[3], upper[3];

    explicit ClipBox(const BBox& b) {
        for (int k = 0; k < 3; ++k) {
            lower[k] = b.lower[k];
            upper[k] = b.upper[k];
        }
    }
};

// The triangle clipped to `box`, in `out` (`scratch` is work space). Only planes the
// triangle's box crosses are clipped against: most triangles are small next to the node,
// so most planes cost one comparison.
const ClipPolygon& clip_triangle_to_box(const LeafTriangle& t, const BBox& tri_box, const ClipBox& box,
                                        ClipPolygon& out, ClipPolygon& scratch) {
    ClipPolygon* current = &out;
    ClipPolygon* other = &scratch;
    current->count = 3;
    const Vec3f* corners[3] = {&t.p0, &t.p1, &t.p2};
    for (int i = 0; i < 3; ++i)
        for (int k = 0; k < 3; ++k) current->vertex[i].v[k] = (*corners[i])[k];
    for (int axis = 0; axis < 3; ++axis) {
        if (tri_box.lower[axis] < box.lower[axis]) {
            clip_half_space(*current, axis, box.lower[axis], false, *other);
            std::swap(current, other);
        }
        if (tri_box.upper[axis] > box.upper[axis]) {
            clip_half_space(*current, axis, box.upper[axis], true, *other);
            std::swap(current, other);
        }
    }
    return *current;
}

// Bounds of a clipped polygon, in double.
struct ClipBounds {
    double lower[3] = {kInfinity, kInfinity, kInfinity};
    double upper[3] = {-kInfinity, -kInfinity, -kInfinity};
    int vertices = 0;

    void grow(const double* v) {
        for (int k = 0; k < 3; ++k) {
            lower[k] = std::min(lower[k], v[k]);
            upper[k] = std::max(upper[k], v[k]);
        }
        ++vertices;
    }
};

// Bounds of `in` clipped to a half-space, without building the polygon: by
// Sutherland–Hodgman's rule they are the bounds of the inside vertices and the crossings.
ClipBounds half_space_bounds(const ClipPolygon& in, int axis, double plane, bool keep_below) {
    ClipBounds b;
    if (in.count == 0) return b;
    auto inside = [&](const DVec3& p) { return keep_below ? p.v[axis] <= plane : p.v[axis] >= plane; };
    const DVec3* a = &in.vertex[in.count - 1];
    bool a_in = inside(*a);
    for (int i = 0; i < in.count; ++i) {
        const DVec3& c = in.vertex[i];
        const bool c_in = inside(c);
        if (a_in != c_in) {
            const double t = (plane - a->v[axis]) / (c.v[axis] - a->v[axis]);
            double cross[3];
            for (int k = 0; k < 3; ++k) cross[k] = a->v[k] + t * (c.v[k] - a->v[k]);
            cross[axis] = plane;
            b.grow(cross);
        }
        if (c_in) b.grow(c.v);
        a = &c;
        a_in = c_in;
    }
    return b;
}

// The double-precision clip rounds each crossing point with a relative error of a few
// 2^-53 of the triangle's coordinates, accumulated over at most 7 clips; 2^-40 of the
// coordinate magnitude bounds that with a wide margin (and is far below one float ulp of
// it, so the bounds stay tight).
constexpr double kClipErrorBound = 0x1p-40;
// Casting to float rounds by at most 2^-24 relative; moving the value out by 2^-22 of
// itself first makes the rounded float lie outside the exact bound by up to a few ulps.
constexpr double kOutwardRounding = 0x1p-22;

inline double coordinate_magnitude(const BBox& tri_box, int axis) {
    return std::max(std::fabs(tri_box.lower[axis]), std::fabs(tri_box.upper[axis]));
}

// Float bounds of the clipped polygon, never smaller than the exact ones: widened by the
// clip error and rounded outwards, then cut back to the triangle's own box and the child
// box (the exact bounds lie inside both). One or two surviving vertices are kept: they are
// the exact point or edge where the triangle touches the child.
BBox conservative_bounds(const ClipBounds& clipped, const BBox& tri_box, const BBox& child_box) {
    BBox out;
    for (int axis = 0; axis < 3; ++axis) {
        const double margin = coordinate_magnitude(tri_box, axis) * kClipErrorBound;
        const double lo = clipped.lower[axis], hi = clipped.upper[axis];
        out.lower[axis] = static_cast<float>(lo - margin - std::fabs(lo) * kOutwardRounding);
        out.upper[axis] = static_cast<float>(hi + margin + std::fabs(hi) * kOutwardRounding);
    }
    return intersect(intersect(out, tri_box), child_box);
}

// Whether the triangle misses the child box even when that is grown by the clip error:
// then it does not touch the child at all (its box in the parent only said it might).
bool misses_grown_box(const LeafTriangle& t, const BBox& tri_box, const BBox& child_box) {
    ClipBox grown(child_box);
    for (int axis = 0; axis < 3; ++axis) {
        const double margin = 2.0 * coordinate_magnitude(tri_box, axis) * kClipErrorBound;
        grown.lower[axis] -= margin;
        grown.upper[axis] += margin;
    }
    ClipPolygon work[2];
    return clip_triangle_to_box(t, tri_box, grown, work[0], work[1]).count == 0;
}

enum class ClipOutcome { kClipped, kFallback, kDisjoint };

// A straddler's bounds in one child. If no vertex survives the clip, either the triangle
// really misses the child (its box in the parent is conservative, so a thin diagonal
// triangle can "straddle" a corner it never reaches) and leaves it, or rounding shrank a
// sliver to nothing: then triangle box ∩ child box stands in (never too small).
ClipOutcome bounds_in_child(const LeafTriangle& t, const BBox& tri_box, const ClipBounds& clipped,
                            const BBox& child_box, BBox& out) {
    if (clipped.vertices > 0) {
        out = conservative_bounds(clipped, tri_box, child_box);
        if (!out.empty()) return ClipOutcome::kClipped;
    }
    if (misses_grown_box(t, tri_box, child_box)) {
        out = BBox{};
        return ClipOutcome::kDisjoint;
    }
    out = intersect(tri_box, child_box);
    return ClipOutcome::kFallback;
}

// ---------------------------------------------------------------------------------------
// SAH

struct SplitPlane {
    int axis = -1;
    float pos = 0.0f;
    double cost = std::numeric_limits<double>::infinity();
    std::uint32_t left_count = 0;   // triangles referenced by the below child
    std::uint32_t right_count = 0;  // triangles referenced by the above child
    bool planar_left = true;        // where triangles lying in the plane go
};

// SAH cost of the planes of one axis of one node, up to the terms every plane of the node
// shares: cost = K_T + K_I / A * weight, weight = lambda * (A_L N_L + A_R N_R). Double
// precision: float areas of scenes with coordinates past 1e19 would overflow.
class AxisCost {
public:
    AxisCost(const BBox& box, int axis, std::uint32_t tri_count, double empty_bonus)
        : lo_(box.lower[axis]), hi_(box.upper[axis]), tri_count_(tri_count), empty_bonus_(empty_bonus) {
        const double da = static_cast<double>(box.upper[(axis + 1) % 3]) - box.lower[(axis + 1) % 3];
        const double db = static_cast<double>(box.upper[(axis + 2) % 3]) - box.lower[(axis + 2) % 3];
        cross_perimeter_ = da + db;
        cross_area_ = da * db;
    }

    // The weight of the plane at `x`, or infinity if the plane is not inside the node or
    // makes no progress (both children would hold everything).
    double weight(float x, std::uint32_t n_left, std::uint32_t n_right) const {
        if (!(x > lo_ && x < hi_)) return kInfinity;
        if (n_left == tri_count_ && n_right == tri_count_) return kInfinity;
        const double left_area = (static_cast<double>(x) - lo_) * cross_perimeter_ + cross_area_;
        const double right_area = (static_cast<double>(hi_) - x) * cross_perimeter_ + cross_area_;
        const double bonus = (n_left == 0 || n_right == 0) ? empty_bonus_ : 1.0;
        return bonus * (left_area * n_left + right_area * n_right);
    }

    bool splittable() const { return hi_ > lo_; }

private:
    float lo_, hi_;
    std::uint32_t tri_count_;
    double empty_bonus_;
    double cross_perimeter_, cross_area_;
};

// The cheapest plane found so far, by weight (see AxisCost).
struct BestPlane {
    double weight = kInfinity;
    float pos = 0.0f;
    std::uint32_t n_left = 0, n_right = 0;
    bool planar_left = true;

    void consider(const AxisCost& sah, float x, std::uint32_t n_left_at_x, std::uint32_t n_right_at_x,
                  bool planar_to_left) {
        const double w = sah.weight(x, n_left_at_x, n_right_at_x);
        if (w < weight) *this = {w, x, n_left_at_x, n_right_at_x, planar_to_left};
    }
};

// One pass over the sorted events of an axis (Wald & Havran's sweep). A plane x takes on
// the left every triangle with bounds [s, e] where s < x, on the right every one with
// e > x; one lying in the plane (s = e = x) goes to the cheaper side. Between two event
// positions the counts are constant and the cost is linear in x, so only the event
// positions themselves are candidates (a plane just inside a gap has the same counts on
// one side and at least as many on the other).
BestPlane sweep_axis(const Event* events, std::uint32_t count, std::uint32_t tri_count, const AxisCost& sah) {
    BestPlane best;  // a local, so the compiler keeps it in registers
    // Triangles started (start or planar event) and ended (end or planar) before the group.
    std::uint32_t started = 0, ended = 0;
    std::uint32_t n_end = 0, n_planar = 0, n_start = 0;  // of the current group
    for (std::uint32_t i = 0; i < count; ++i) {
        const float p = events[i].pos;
        const EventType type = events[i].type();
        n_end += type == kEnd;
        n_planar += type == kPlanar;
        n_start += type == kStart;
        if (i + 1 < count && events[i + 1].pos == p) continue;  // the group at p goes on

        const std::uint32_t n_right = tri_count - ended - n_end - n_planar;
        best.consider(sah, p, started + n_planar, n_right, true);
        if (n_planar > 0) best.consider(sah, p, started, n_right + n_planar, false);
        started += n_planar + n_start;
        ended += n_end + n_planar;
        n_end = n_planar = n_start = 0;
    }
    return best;
}

// ---------------------------------------------------------------------------------------
// The builder

// Where a triangle goes when its node splits.
enum Side : std::uint8_t { kBoth = 0, kLeftOnly = 1, kRightOnly = 2 };

struct BuildTask {
    std::uint32_t node;
    std::uint32_t depth;
    std::uint32_t tri_count;
    std::uint64_t budget;       // references this subtree may hold
    BBox box;
    std::size_t events_begin;   // axis 0, then 1, then 2, contiguous in the arena
    AxisCounts axis_count;
};

inline std::size_t total(const AxisCounts& c) { return std::size_t{c[0]} + c[1] + c[2]; }

// The top of the tree is built on one thread down to this depth; the subtrees met there
// are independent (their own events, budget and nodes) and are built in parallel, then
// appended in a fixed order. The depth is fixed, not derived from the thread count, so the
// tree is the same for any number of threads. 2^6 = 64 subtrees keep 16 cores busy
// despite their uneven sizes, while the serial top is 6 of conference's ~29 levels.
constexpr std::uint32_t kParallelDepth = 6;
// A smaller subtree at that depth is built where it is met: a thread of its own would
// cost more than it saves.
constexpr std::uint32_t kMinParallelTriangles = 1024;
// Builders of subtrees never defer.
constexpr std::uint32_t kNoDeferral = std::numeric_limits<std::uint32_t>::max();

// A subtree left for a worker: its task, with its events moved out of the arena.
struct DeferredSubtree {
    BuildTask task;  // events_begin = 0: the events are `events`
    std::vector<Event> events;
};

// Counts over the non-empty leaves, for the tree's stats.
struct LeafTally {
    std::uint64_t nonempty = 0;
    std::uint64_t depth_sum = 0;
    std::uint32_t max_depth = 0;

    void add(const LeafTally& o) {
        nonempty += o.nonempty;
        depth_sum += o.depth_sum;
        max_depth = std::max(max_depth, o.max_depth);
    }
};

// A subtree built alone: nodes[0] is its root, child and reference indices are its own.
struct BuiltSubtree {
    std::vector<KdNode> nodes;
    std::vector<std::uint32_t> refs;
    LeafTally leaves;
    KdBuildReport report;  // its counters
};

void add_counters(KdBuildReport& into, const KdBuildReport& from) {
    into.empty_leaves += from.empty_leaves;
    into.depth_limited_leaves += from.depth_limited_leaves;
    into.budget_limited_leaves += from.budget_limited_leaves;
    into.clip_fallbacks += from.clip_fallbacks;
}

class KdBuilder {
public:
    KdBuilder(const std::vector<LeafTriangle>& tris, const KdBuildParams& params, KdBuildReport& report,
              const std::atomic<bool>* cancel, std::uint32_t defer_depth = kNoDeferral)
        : tris_(tris),
          params_(params),
          report_(report),
          cancel_(cancel),
          defer_depth_(defer_depth),
          side_(tris.size(), kBoth),
          straddler_slot_(tris.size()) {}

    // The whole tree, with the subtrees below kParallelDepth built on `threads` threads.
    void build(KdTree& tree, unsigned threads);
    // One deferred subtree (this builder's report_ collects its counters).
    BuiltSubtree build_subtree(DeferredSubtree& subtree);

private:
    void run_tasks();
    void defer(const BuildTask& task);
    void build_deferred(unsigned threads);
    void append_subtree(std::uint32_t slot, const BuiltSubtree& subtree);
    BuildTask make_root(KdTree& tree);
    void process(const BuildTask& task);
    SplitPlane best_split(const BuildTask& task) const;
    bool should_split(const BuildTask& task, const SplitPlane& split);
    void make_leaf(const BuildTask& task);
    void split(const BuildTask& task, const SplitPlane& plane);
    void split_off_empty(const BuildTask& task, const SplitPlane& plane, const std::array<BBox, 2>& children,
                         std::uint32_t child);
    void classify(const Event* axis_events, std::uint32_t count, const SplitPlane& split);
    std::array<std::uint32_t, 2> clip_straddlers(const BuildTask& task, const SplitPlane& plane,
                                                 const std::array<BBox, 2>& children);
    void distribute_events(const BuildTask& task, Event* below_out, Event* above_out, AxisCounts& below_counts,
                           AxisCounts& above_counts);
    void assemble_children(const BuildTask& task, AxisCounts& below_counts, AxisCounts& above_counts);
    Event* events(std::size_t at) { return arena_.data() + at; }
    const Event* events(std::size_t at) const { return arena_.data() + at; }
    void reserve_arena(std::size_t size);

    const std::vector<LeafTriangle>& tris_;
    const KdBuildParams& params_;
    KdBuildReport& report_;
    const std::atomic<bool>* cancel_;     // polled once per node
    std::uint32_t defer_depth_;           // tasks at this depth go to deferred_
    std::vector<DeferredSubtree> deferred_;
    std::vector<Side> side_;              // valid for the triangles of the node being split
    std::vector<Event> arena_;            // event lists of pending tasks, a stack
    std::vector<BuildTask> stack_;
    std::vector<KdNode> nodes_;
    std::vector<std::uint32_t> refs_;
    // Scratch of one split, reused so the build allocates only while they grow.
    std::vector<std::uint32_t> straddlers_;
    std::vector<std::uint32_t> straddler_slot_;          // triangle -> index in straddlers_
    std::vector<std::array<BBox, 2>> straddler_boxes_;   // clipped bounds: below, above child
    std::array<std::vector<Event>, 3> new_below_, new_above_;  // replaced straddler events, per axis
    std::vector<Event> sort_scratch_;

    LeafTally leaves_;
    std::size_t parallel_subtrees_ = 0;
};

void KdBuilder::reserve_arena(std::size_t size) {
    // Grows geometrically; never shrinks, so the zero-filling of resize() happens only on growth.
    if (arena_.size() < size) arena_.resize(std::max(size, arena_.size() + arena_.size() / 2));
}

// Root box and events of every finite triangle, each axis sorted once.
BuildTask KdBuilder::make_root(KdTree& tree) {
    std::array<std::vector<Event>, 3> root_events;
    std::uint32_t valid = 0;
    for (std::uint32_t i = 0; i < tris_.size(); ++i) {
        const LeafTriangle& t = tris_[i];
        if (!all_finite(t.p0) || !all_finite(t.p1) || !all_finite(t.p2)) {
            ++report_.skipped_triangles;
            continue;
        }
        const BBox box = triangle_box(t);
        tree.bounds.grow(box);
        for (int axis = 0; axis < 3; ++axis) push_events(root_events[axis], box, axis, i);
        ++valid;
    }
    BuildTask root{0, 0, valid, params_.ref_budget, tree.bounds, 0, {}};
    std::size_t at = 0;
    reserve_arena(root_events[0].size() + root_events[1].size() + root_events[2].size());
    for (int axis = 0; axis < 3; ++axis) {
        std::vector<Event>& list = root_events[axis];
        sort_events(list, sort_scratch_);
        std::copy(list.begin(), list.end(), events(at));
        root.axis_count[axis] = static_cast<std::uint32_t>(list.size());
        at += list.size();
    }
    return root;
}

void KdBuilder::build(KdTree& tree, unsigned threads) {
    nodes_.push_back(KdNode::leaf(0, 0));
    throw_if_cancelled(cancel_);
    stack_.push_back(make_root(tree));
    run_tasks();
    build_deferred(threads);
    tree.nodes = std::move(nodes_);
    tree.refs = std::move(refs_);

    TreeStats& s = tree.stats;
    s.nodes = tree.nodes.size();
    s.leaves = leaves_.nonempty + report_.empty_leaves;
    s.tri_refs = tree.refs.size();
    s.max_depth = leaves_.max_depth;
    s.parallel_subtrees = parallel_subtrees_;
    const auto nonempty = static_cast<double>(leaves_.nonempty);
    s.mean_leaf_depth = leaves_.nonempty ? static_cast<double>(leaves_.depth_sum) / nonempty : 0.0;
    s.mean_tris_per_leaf = leaves_.nonempty ? static_cast<double>(s.tri_refs) / nonempty : 0.0;
}

void KdBuilder::run_tasks() {
    while (!stack_.empty()) {
        throw_if_cancelled(cancel_);
        const BuildTask task = stack_.back();
        stack_.pop_back();
        process(task);
    }
}

BuiltSubtree KdBuilder::build_subtree(DeferredSubtree& subtree) {
    nodes_.assign(1, KdNode::leaf(0, 0));
    refs_.clear();
    leaves_ = {};
    arena_ = std::move(subtree.events);
    BuildTask root = subtree.task;
    root.node = 0;
    stack_.push_back(root);
    run_tasks();
    BuiltSubtree built{std::move(nodes_), std::move(refs_), leaves_, report_};
    nodes_ = {};
    refs_ = {};
    report_ = {};
    return built;
}

// Moves the task's events out of the arena (whose space the next task reuses) and leaves
// its node a placeholder until the subtree is appended.
void KdBuilder::defer(const BuildTask& task) {
    DeferredSubtree subtree{task, {}};
    subtree.task.events_begin = 0;
    const Event* first = events(task.events_begin);
    subtree.events.assign(first, first + total(task.axis_count));
    deferred_.push_back(std::move(subtree));
}

// Builds the deferred subtrees, the largest first so the last to finish are small, with
// one builder (and its per-triangle scratch) per worker, and appends them in the order
// they were deferred, whichever thread built them.
void KdBuilder::build_deferred(unsigned threads) {
    if (deferred_.empty()) return;
    parallel_subtrees_ = deferred_.size();
    std::vector<std::uint32_t> by_size(deferred_.size());
    std::iota(by_size.begin(), by_size.end(), 0u);
    std::stable_sort(by_size.begin(), by_size.end(), [&](std::uint32_t a, std::uint32_t b) {
        return deferred_[a].task.tri_count > deferred_[b].task.tri_count;
    });
    std::vector<BuiltSubtree> built(deferred_.size());
    const unsigned workers = threads == 0 ? hardware_threads() : threads;
    std::vector<KdBuildReport> worker_reports(workers);
    std::vector<std::optional<KdBuilder>> builders(workers);
    parallel_chunks(deferred_.size(), 1, workers, [&](std::size_t begin, std::size_t end, unsigned worker) {
        if (!builders[worker]) builders[worker].emplace(tris_, params_, worker_reports[worker], cancel_);
        for (std::size_t k = begin; k < end; ++k) built[by_size[k]] = builders[worker]->build_subtree(deferred_[by_size[k]]);
    });
    for (std::size_t k = 0; k < deferred_.size(); ++k) {
        append_subtree(deferred_[k].task.node, built[k]);
        built[k] = {};
    }
    deferred_.clear();
}

// Puts a subtree's root into its placeholder `slot` and its other nodes at the end,
// renumbering child and reference indices (children stay adjacent pairs).
void KdBuilder::append_subtree(std::uint32_t slot, const BuiltSubtree& subtree) {
    // Local node i > 0 goes to base + i - 1.
    const std::size_t base = nodes_.size();
    const std::size_t ref_base = refs_.size();
    if (base + subtree.nodes.size() > kKdMaxIndex || ref_base + subtree.refs.size() > kKdMaxIndex) {
        throw std::length_error("build_kd_tree: the tree needs more than 2^30 nodes or references");
    }
    const auto relocate = [&](const KdNode& n) {
        if (n.is_leaf()) return KdNode::leaf(static_cast<std::uint32_t>(n.first_ref() + ref_base), n.ref_count());
        return KdNode::interior(n.axis(), n.split(), static_cast<std::uint32_t>(n.below_child() - 1 + base));
    };
    nodes_[slot] = relocate(subtree.nodes[0]);
    for (std::size_t i = 1; i < subtree.nodes.size(); ++i) nodes_.push_back(relocate(subtree.nodes[i]));
    refs_.insert(refs_.end(), subtree.refs.begin(), subtree.refs.end());
    leaves_.add(subtree.leaves);
    add_counters(report_, subtree.report);
}

void KdBuilder::process(const BuildTask& task) {
    if (task.depth == defer_depth_ && task.tri_count >= kMinParallelTriangles) {
        defer(task);
        return;
    }
    if (task.tri_count > 0 && task.depth < static_cast<std::uint32_t>(params_.max_depth)) {
        const SplitPlane plane = best_split(task);
        if (should_split(task, plane)) {
            split(task, plane);
            return;
        }
    } else if (task.tri_count > 0) {
        ++report_.depth_limited_leaves;
    }
    make_leaf(task);
}

SplitPlane KdBuilder::best_split(const BuildTask& task) const {
    SplitPlane best;
    const double area = surface_area(task.box);
    if (!(area > 0.0)) return best;  // a point or a line: no SAH, no split
    std::size_t at = task.events_begin;
    for (int axis = 0; axis < 3; ++axis) {
        const AxisCost sah(task.box, axis, task.tri_count, params_.empty_bonus);
        if (sah.splittable()) {
            const BestPlane b = sweep_axis(events(at), task.axis_count[axis], task.tri_count, sah);
            const double cost = params_.traversal_cost + params_.intersection_cost * b.weight / area;
            if (cost < best.cost) best = {axis, b.pos, cost, b.n_left, b.n_right, b.planar_left};
        }
        at += task.axis_count[axis];
    }
    return best;
}

// Automatic termination (split only if cheaper than intersecting everything here), the
// reference budget, and the 30-bit child index of the node format.
bool KdBuilder::should_split(const BuildTask& task, const SplitPlane& plane) {
    if (plane.axis < 0) return false;
    if (plane.cost >= static_cast<double>(params_.intersection_cost) * task.tri_count) return false;
    if (std::uint64_t{plane.left_count} + plane.right_count > task.budget) {
        ++report_.budget_limited_leaves;
        return false;
    }
    return nodes_.size() + 2 <= kKdMaxIndex;
}

void KdBuilder::make_leaf(const BuildTask& task) {
    // Every triangle has exactly one start or planar event per axis.
    const auto first = static_cast<std::uint32_t>(refs_.size());
    const Event* axis0 = events(task.events_begin);
    for (std::uint32_t i = 0; i < task.axis_count[0]; ++i)
        if (axis0[i].type() != kEnd) refs_.push_back(axis0[i].tri());
    // Scene order inside a leaf: neighbouring triangles are usually neighbours in memory.
    std::sort(refs_.begin() + first, refs_.end());
    nodes_[task.node] = KdNode::leaf(first, static_cast<std::uint32_t>(refs_.size()) - first);
    leaves_.max_depth = std::max(leaves_.max_depth, task.depth);
    // The budget this subtree leaves unused goes to the next pending task (the nearest
    // unbuilt subtree, built next): the sum of pending budgets and emitted references
    // never exceeds the root's budget, yet no share is wasted on a subtree that
    // terminated early.
    if (!stack_.empty()) stack_.back().budget += task.budget - task.tri_count;
    if (task.tri_count == 0) {
        ++report_.empty_leaves;
        return;
    }
    ++leaves_.nonempty;
    leaves_.depth_sum += task.depth;
}

// Marks each triangle left-only, right-only or both from its bounds [s, e] on the split
// axis: e <= plane is left-only, s >= plane right-only (a triangle lying in the plane goes
// to the side the sweep chose), s < plane < e both. A triangle's start event precedes its
// end event, so one pass decides. Triangles that stay `both` are collected for clipping.
void KdBuilder::classify(const Event* axis_events, std::uint32_t count, const SplitPlane& split) {
    straddlers_.clear();
    const float plane = split.pos;
    const Side in_plane = split.planar_left ? kLeftOnly : kRightOnly;
    for (std::uint32_t i = 0; i < count; ++i) {
        const Event e = axis_events[i];
        const std::uint32_t tri = e.tri();
        switch (e.type()) {
            case kStart:
                side_[tri] = e.pos >= plane ? kRightOnly : kBoth;
                break;
            case kEnd:
                if (e.pos <= plane) {
                    side_[tri] = kLeftOnly;
                } else if (side_[tri] == kBoth) {
                    straddlers_.push_back(tri);
                }
                break;
            case kPlanar:
                side_[tri] = e.pos < plane ? kLeftOnly : (e.pos > plane ? kRightOnly : in_plane);
                break;
        }
    }
}

// Straddling triangles get new bounds in each child: the triangle clipped to the child
// box. Returns how many of them turned out to miss the below and the above child.
std::array<std::uint32_t, 2> KdBuilder::clip_straddlers(const BuildTask& task, const SplitPlane& plane,
                                                        const std::array<BBox, 2>& children) {
    // Grows only: every slot in use is written below, and shrinking then growing again
    // would construct the boxes anew at every split.
    if (straddler_boxes_.size() < straddlers_.size()) straddler_boxes_.resize(straddlers_.size());
    std::array<std::uint32_t, 2> missed{0, 0};
    const ClipBox node_box(task.box);
    ClipPolygon work[2];
    for (std::uint32_t slot = 0; slot < straddlers_.size(); ++slot) {
        const std::uint32_t tri = straddlers_[slot];
        straddler_slot_[tri] = slot;
        const LeafTriangle& t = tris_[tri];
        const BBox tri_box = triangle_box(t);
        const ClipPolygon& in_node = clip_triangle_to_box(t, tri_box, node_box, work[0], work[1]);
        for (int child = 0; child < 2; ++child) {
            const bool below = child == 0;
            const ClipBounds clipped = half_space_bounds(in_node, plane.axis, plane.pos, below);
            const ClipOutcome outcome =
                bounds_in_child(t, tri_box, clipped, children[child], straddler_boxes_[slot][child]);
            report_.clip_fallbacks += outcome == ClipOutcome::kFallback;
            missed[child] += outcome == ClipOutcome::kDisjoint;
        }
    }
    return missed;
}

// Merges the sorted `extra` into the sorted out[0, count), which has room behind it, from
// the back: events before the first insertion point are not touched. New events that all
// go behind or all in front of the old ones (a child's new bounds on the split axis are
// all at the split plane) are moved as blocks.
void merge_into(Event* out, std::size_t count, const std::vector<Event>& extra) {
    if (extra.empty()) return;
    if (count == 0 || !EventLess{}(extra.front(), out[count - 1])) {
        std::copy(extra.begin(), extra.end(), out + count);
        return;
    }
    if (EventLess{}(extra.back(), out[0])) {
        std::memmove(out + extra.size(), out, count * sizeof(Event));
        std::copy(extra.begin(), extra.end(), out);
        return;
    }
    std::size_t i = count, j = extra.size(), at = count + extra.size();
    while (j > 0) {
        if (i > 0 && EventLess{}(extra[j - 1], out[i - 1])) {
            out[--at] = out[--i];
        } else {
            out[--at] = extra[--j];
        }
    }
}

// Sorts the new events of a child's axis list and merges them into the `count` events at
// `out`. Returns the list's new length.
std::uint32_t merge_new_events(Event* out, std::size_t count, std::vector<Event>& added,
                               std::vector<Event>& sort_scratch) {
    sort_events(added, sort_scratch);
    merge_into(out, count, added);
    return static_cast<std::uint32_t>(count + added.size());
}

// Whether a straddler's event is still right for a child whose bounds of the triangle
// on this axis are [lo, hi] (empty if it misses the child); appends the events that
// replace it to `emitted` if not.
// Clipping often leaves a bound unchanged, and each kept event needs no sorting.
bool carry_or_replace(const Event& e, float lo, float hi, std::vector<Event>& emitted) {
    if (lo > hi) return false;  // the triangle misses this child
    const bool flat = lo == hi;
    const std::uint32_t tri = e.tri();
    switch (e.type()) {
        case kStart:
            if (!flat && e.pos == lo) return true;
            emitted.push_back(Event::make(lo, flat ? kPlanar : kStart, tri));
            return false;
        case kEnd:
            if (!flat && e.pos == hi) return true;
            if (!flat) emitted.push_back(Event::make(hi, kEnd, tri));
            return false;
        case kPlanar:
            if (flat && e.pos == lo) return true;
            if (flat) {
                emitted.push_back(Event::make(lo, kPlanar, tri));
            } else {
                emitted.push_back(Event::make(lo, kStart, tri));
                emitted.push_back(Event::make(hi, kEnd, tri));
            }
            return false;
    }
    return false;
}

// Events of one-sided triangles go to their child unchanged and so stay sorted (one
// linear pass, written branch-free: every event is stored on both sides and the cursor of
// the side it belongs to advances). A straddler's event stays where its clipped bound is
// unchanged; the replacements of the others are sorted (few) and merged in.
void KdBuilder::distribute_events(const BuildTask& task, Event* below_out, Event* above_out,
                                  AxisCounts& below_counts, AxisCounts& above_counts) {
    const Event* in = events(task.events_begin);
    for (int axis = 0; axis < 3; ++axis) {
        std::vector<Event>& new_below = new_below_[axis];
        std::vector<Event>& new_above = new_above_[axis];
        new_below.clear();
        new_above.clear();
        std::size_t n_below = 0, n_above = 0;
        for (std::uint32_t i = 0; i < task.axis_count[axis]; ++i) {
            const Event e = in[i];
            const Side s = side_[e.tri()];
            below_out[n_below] = e;
            above_out[n_above] = e;
            bool to_below = s == kLeftOnly, to_above = s == kRightOnly;
            if (s == kBoth) {
                const std::array<BBox, 2>& boxes = straddler_boxes_[straddler_slot_[e.tri()]];
                to_below = carry_or_replace(e, boxes[0].lower[axis], boxes[0].upper[axis], new_below);
                to_above = carry_or_replace(e, boxes[1].lower[axis], boxes[1].upper[axis], new_above);
            }
            n_below += to_below;
            n_above += to_above;
        }
        in += task.axis_count[axis];
        below_counts[axis] = merge_new_events(below_out, n_below, new_below, sort_scratch_);
        above_counts[axis] = merge_new_events(above_out, n_above, new_above, sort_scratch_);
        below_out += below_counts[axis];
        above_out += above_counts[axis];
    }
}

// Builds the children's event lists in place of the parent's. They are assembled above
// the parent's events (the above child's lists first), then moved down over them: the above
// child to the parent's start, the below child behind it, so the below child, processed
// next, is on top of the arena stack. Neither move overwrites a list still to be moved (the
// above child is at most its capacity long). A child has at most the parent's events plus
// two new events per straddler and axis.
void KdBuilder::assemble_children(const BuildTask& task, AxisCounts& below_counts, AxisCounts& above_counts) {
    const std::size_t parent_events = total(task.axis_count);
    const std::size_t child_capacity = parent_events + 6 * straddlers_.size();
    const std::size_t above_at = task.events_begin + parent_events;
    const std::size_t below_at = above_at + child_capacity;
    reserve_arena(below_at + child_capacity);
    distribute_events(task, events(below_at), events(above_at), below_counts, above_counts);
    const std::size_t above_events = total(above_counts);
    std::memmove(events(task.events_begin), events(above_at), above_events * sizeof(Event));
    std::memmove(events(task.events_begin + above_events), events(below_at), total(below_counts) * sizeof(Event));
}

// A split with an empty side (cutting off empty space): no triangle touches the empty
// child, so the other one keeps the parent's events exactly, where they are.
void KdBuilder::split_off_empty(const BuildTask& task, const SplitPlane& plane, const std::array<BBox, 2>& children,
                                std::uint32_t child) {
    const std::uint32_t depth = task.depth + 1;
    const bool below_empty = plane.left_count == 0;
    const BuildTask empty{below_empty ? child : child + 1, depth, 0, 0, children[below_empty ? 0 : 1],
                          task.events_begin, AxisCounts{}};
    const BuildTask full{below_empty ? child + 1 : child, depth, task.tri_count, task.budget,
                         children[below_empty ? 1 : 0], task.events_begin, task.axis_count};
    // Below child first (depth-first layout); the empty child holds no arena space.
    stack_.push_back(below_empty ? full : empty);
    stack_.push_back(below_empty ? empty : full);
}

void KdBuilder::split(const BuildTask& task, const SplitPlane& plane) {
    std::array<BBox, 2> children{task.box, task.box};  // below, above
    children[0].upper[plane.axis] = plane.pos;
    children[1].lower[plane.axis] = plane.pos;
    const auto child = static_cast<std::uint32_t>(nodes_.size());
    nodes_.push_back(KdNode::leaf(0, 0));
    nodes_.push_back(KdNode::leaf(0, 0));
    nodes_[task.node] = KdNode::interior(plane.axis, plane.pos, child);
    if (plane.left_count == 0 || plane.right_count == 0) {
        split_off_empty(task, plane, children, child);
        return;
    }

    std::size_t axis_begin = task.events_begin;
    for (int axis = 0; axis < plane.axis; ++axis) axis_begin += task.axis_count[axis];
    classify(events(axis_begin), task.axis_count[plane.axis], plane);
    const std::array<std::uint32_t, 2> missed = clip_straddlers(task, plane, children);
    AxisCounts below_counts{}, above_counts{};
    assemble_children(task, below_counts, above_counts);

    // Children share the budget in proportion to their references; each share covers its
    // child's references because should_split checked left + right <= budget (and
    // straddlers that missed a child only lower the counts).
    const std::uint32_t below_tris = plane.left_count - missed[0];
    const std::uint32_t above_tris = plane.right_count - missed[1];
    const std::uint64_t refs = std::uint64_t{below_tris} + above_tris;
    const std::uint64_t below_budget = refs ? task.budget * below_tris / refs : task.budget / 2;
    const std::uint32_t depth = task.depth + 1;
    stack_.push_back({child + 1, depth, above_tris, task.budget - below_budget, children[1], task.events_begin,
                      above_counts});
    stack_.push_back({child, depth, below_tris, below_budget, children[0], task.events_begin + total(above_counts),
                      below_counts});
}

}  // namespace

KdBuildParams resolve_kd_build_params(std::uint64_t triangle_count, const KdBuildConfig& config) {
    KdBuildParams p;
    p.traversal_cost = config.traversal_cost;
    p.intersection_cost = config.intersection_cost;
    p.empty_bonus = config.empty_bonus;
    if (config.max_depth >= 0) {
        p.max_depth = std::min(config.max_depth, kKdMaxDepth);
    } else {
        const double log_n = triangle_count > 1 ? std::log2(static_cast<double>(triangle_count)) : 0.0;
        p.max_depth = std::min(static_cast<int>(std::lround(8.0 + 1.3 * log_n)), kKdMaxDepth);
    }
    // The budget must cover the root's own references, and leaf ranges start at a 32-bit index.
    const double budget = static_cast<double>(std::max(config.ref_budget_factor, 1.0f)) *
                              static_cast<double>(triangle_count) + config.ref_budget_slack;
    constexpr double kMaxRefs = std::numeric_limits<std::uint32_t>::max();
    p.ref_budget = static_cast<std::uint64_t>(std::min(budget, kMaxRefs));
    return p;
}

KdTree build_kd_tree(std::span<const Vec3f> vertices, std::span<const std::uint32_t> indices,
                     const KdBuildConfig& config, KdBuildReport& report, const std::atomic<bool>* cancel) {
    const auto start = std::chrono::steady_clock::now();
    const std::size_t tri_count = indices.size() / 3;
    if (tri_count > kKdMaxIndex) throw std::length_error("build_kd_tree: more than 2^30 - 1 triangles");
    for (std::size_t i = 0; i < 3 * tri_count; ++i)
        if (indices[i] >= vertices.size()) throw std::out_of_range("build_kd_tree: vertex index out of range");

    KdTree tree;
    tree.tris.resize(tri_count);
    for (std::size_t i = 0; i < tri_count; ++i) {
        tree.tris[i] = {vertices[indices[3 * i]], vertices[indices[3 * i + 1]], vertices[indices[3 * i + 2]],
                        static_cast<std::uint32_t>(i)};
    }
    report = {};
    report.params = resolve_kd_build_params(tri_count, config);
    KdBuilder(tree.tris, report.params, report, cancel, kParallelDepth).build(tree, config.threads);
    tree.stats.build_threads = config.threads == 0 ? hardware_threads() : config.threads;

    TreeStats& s = tree.stats;
    s.tree = "bsp";
    s.bytes = tree.nodes.size() * sizeof(KdNode) + tree.refs.size() * sizeof(std::uint32_t) +
              tree.tris.size() * sizeof(LeafTriangle);
    s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return tree;
}

KdTree build_kd_tree(std::span<const Vec3f> vertices, std::span<const std::uint32_t> indices,
                     const KdBuildConfig& config, const std::atomic<bool>* cancel) {
    KdBuildReport report;
    return build_kd_tree(vertices, indices, config, report, cancel);
}

}  // namespace tandem
