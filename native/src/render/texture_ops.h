// The colour and math nodes between an Image Texture and the input it drives (Mix, Invert,
// Math, Brightness/Contrast, Separate Color, Clamp, Color Ramp), as the steps Cycles
// applies to the looked-up and decoded value: each of those nodes, with its other inputs
// unlinked, is an affine map of the one linked (clamped where the node clamps), a
// colour-to-float conversion, or a ramp table, so the export reduces a chain of them to
// a list of TextureOps (addon/export/colour_nodes.py).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "../core/vec.h"

namespace tandem {

// Rec. 709 luminance, Blender's default scene-linear space: what Cycles' colour-to-float
// conversion takes (linear_rgb_to_gray, OpenColorIO's coefficients for Linear Rec.709).
constexpr Vec3f kLuminanceWeights{0.2126729f, 0.7151522f, 0.0721750f};

inline bool is_grey(const Vec3f& c) { return c.x == c.y && c.y == c.z; }

// A colour to a float as Cycles converts one linked into a float socket, given as grey:
// a grey colour is its value exactly (a grey image's 1 stays 1; the weights add up to
// just below it).
inline Vec3f grey_of(const Vec3f& c) {
    const float g = is_grey(c) ? c.x : dot(c, kLuminanceWeights);
    return {g, g, g};
}

struct TextureOp {
    enum class Kind : std::uint8_t {
        Affine,  // clamp(matrix c + offset, low, high), per channel
        Grey,    // grey_of(c): the value entering a float socket
        Ramp,    // Cycles' Color Ramp table read at c.x (the Fac, a float)
    };
    Kind kind = Kind::Affine;
    std::array<float, 9> matrix{1.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f, 1.0f};  // row-major
    Vec3f offset{0.0f, 0.0f, 0.0f};
    float low = -std::numeric_limits<float>::infinity();
    float high = std::numeric_limits<float>::infinity();
    std::vector<Vec3f> ramp;   // Ramp: at least 2 entries, for Fac 0 .. 1 evenly
    bool interpolate = true;   // Ramp: between entries (every interpolation but Constant)

    Vec3f apply(const Vec3f& c) const {
        switch (kind) {
            case Kind::Grey: return grey_of(c);
            case Kind::Ramp: return ramp_at(c.x);
            case Kind::Affine: break;
        }
        return {row(0, c.x, c.y, c.z), row(1, c.x, c.y, c.z), row(2, c.x, c.y, c.z)};
    }

    // Cycles' rgb_ramp_lookup without extrapolation: Fac clamped to [0, 1] (NaN to 0),
    // the entry below it, blended toward the next by the remainder (kept between the
    // two, which the float blend can pass by a rounding).
    Vec3f ramp_at(float fac) const {
        const float last = static_cast<float>(ramp.size() - 1);
        const float f = (fac >= 0.0f ? std::min(fac, 1.0f) : 0.0f) * last;
        const auto i = static_cast<std::size_t>(std::min(f, last));
        const float t = f - static_cast<float>(i);
        if (!interpolate || !(t > 0.0f)) return ramp[i];
        const Vec3f& a = ramp[i];
        const Vec3f& b = ramp[i + 1];
        const Vec3f blend = a * (1.0f - t) + b * t;
        return vmin(vmax(blend, vmin(a, b)), vmax(a, b));
    }

    // Carries per-channel bounds [lo, hi] on the values entering this step to bounds on
    // those leaving it; `grey` says whether every value is grey, before and after. The
    // bounds are exact: each step's float arithmetic (no contraction, CMakeLists.txt) is
    // monotone in each input, so its ends come from the same arithmetic at the ends.
    void bound(Vec3f& lo, Vec3f& hi, bool& grey) const {
        switch (kind) {
            case Kind::Grey: {
                // Weights > 0: the dot product grows with each channel. Grey inputs pass
                // as they are: those in the box, if it holds any.
                float g_lo = dot(lo, kLuminanceWeights), g_hi = dot(hi, kLuminanceWeights);
                const float grey_lo = std::max({lo.x, lo.y, lo.z}), grey_hi = std::min({hi.x, hi.y, hi.z});
                if (grey_lo <= grey_hi) {
                    g_lo = std::min(g_lo, grey_lo);
                    g_hi = std::max(g_hi, grey_hi);
                }
                lo = Vec3f(g_lo);
                hi = Vec3f(g_hi);
                grey = true;
                return;
            }
            case Kind::Ramp: {
                // Every value lies between the two entries it blends, those from the one
                // below lo's Fac to the one above hi's.
                const float last = static_cast<float>(ramp.size() - 1);
                const auto index = [&](float fac) { return (fac >= 0.0f ? std::min(fac, 1.0f) : 0.0f) * last; };
                const auto first = static_cast<std::size_t>(std::floor(index(lo.x)));
                const auto end = std::min(static_cast<std::size_t>(std::ceil(index(hi.x))), ramp.size() - 1);
                lo = hi = ramp[first];
                grey = true;
                for (std::size_t i = first; i <= end; ++i) {
                    lo = vmin(lo, ramp[i]);
                    hi = vmax(hi, ramp[i]);
                    grey = grey && is_grey(ramp[i]);
                }
                return;
            }
            case Kind::Affine: break;
        }
        // Per row, the input end that makes each term smallest (largest).
        const auto pick = [&](int r, int j, bool lower) { return (matrix[3 * r + j] >= 0.0f) == lower ? lo[j] : hi[j]; };
        Vec3f out_lo, out_hi;
        for (int r = 0; r < 3; ++r) {
            out_lo[r] = row(r, pick(r, 0, true), pick(r, 1, true), pick(r, 2, true));
            out_hi[r] = row(r, pick(r, 0, false), pick(r, 1, false), pick(r, 2, false));
        }
        lo = out_lo;
        hi = out_hi;
        // Grey out: every row the same (the same arithmetic on the same input); or grey in,
        // through a diagonal of equal entries (x m + b alike in every channel).
        const auto& m = matrix;
        const bool same_rows = m[0] == m[3] && m[3] == m[6] && m[1] == m[4] && m[4] == m[7] && m[2] == m[5] &&
                               m[5] == m[8];
        const bool scalar_diagonal = m[1] == 0.0f && m[2] == 0.0f && m[3] == 0.0f && m[5] == 0.0f && m[6] == 0.0f &&
                                     m[7] == 0.0f && m[0] == m[4] && m[4] == m[8];
        const bool same_offsets = offset.x == offset.y && offset.y == offset.z;
        grey = same_offsets && (same_rows || (grey && scalar_diagonal));
    }

private:
    // Row r of the affine step at (x, y, z), clamped: the one expression apply() and
    // bound() both evaluate.
    // A NaN (inf - inf from terms past float) becomes `low`: within the bounds, whose ends
    // then lie past float themselves unless `low` is finite.
    float row(int r, float x, float y, float z) const {
        const float v = matrix[3 * r] * x + matrix[3 * r + 1] * y + matrix[3 * r + 2] * z + offset[r];
        return std::min(std::max(low, v), high);
    }
};

// Applies `ops` in order; a value past float on the way (huge texels scaled up) is 0 at
// the end, which the bounds include whenever a step may overflow.
inline Vec3f apply_texture_ops(const std::vector<TextureOp>& ops, Vec3f c) {
    for (const TextureOp& op : ops) c = op.apply(c);
    if (!all_finite(c)) {
        c = {std::isfinite(c.x) ? c.x : 0.0f, std::isfinite(c.y) ? c.y : 0.0f, std::isfinite(c.z) ? c.z : 0.0f};
    }
    return c;
}

}  // namespace tandem
