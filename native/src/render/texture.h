// Image textures: RGB texels looked up by UV with Blender's Image Texture node conventions
// (bilinear "Linear" or nearest "Closest" interpolation, texel centres at (i + 0.5) / width,
// v = 0 at the bottom row; extension Repeat, Extend, Clip or Mirror), after an affine map
// of the UV (the Mapping and Vector Math nodes between the UV map and the image node).
// sRGB-encoded images (8-bit sRGB files) are decoded after interpolation, as Cycles does
// (svm_image.h: interpolate, then color_srgb_to_linear), so its renders and Tandem's agree.
// On a factor input (Roughness, Metallic, Alpha) a texture gives one number, as Blender
// converts a colour linked to a float socket: its luminance (scalar()). Colour and math
// nodes after the image apply to the decoded value (texture_ops.h).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "../core/vec.h"
#include "procedural.h"
#include "texture_ops.h"

namespace tandem {

enum class TextureExtension : std::uint8_t {
    Repeat,  // tile the image (Blender's default)
    Extend,  // repeat the edge texels outside [0, 1]
    Clip,    // black outside [0, 1]
    Mirror,  // tile the image, every other copy mirrored
};

enum class TextureInterpolation : std::uint8_t {
    Linear,   // bilinear between the four nearest texel centres (Blender's default)
    Closest,  // the texel the point lies in
    Cubic,    // uniform cubic B-spline over the 4 x 4 nearest texel centres (Cycles' Cubic and Smart)
};

// A point in a texture's source space, in double: tiled UVs far from 0 and the small
// steps of a bump's derivatives keep their fractions.
struct TexturePoint {
    double x = 0.0, y = 0.0, z = 0.0;
};

// Where a texture is read (Texture::source).
enum class TextureSource : std::uint8_t {
    Uv,           // the UV map: (u, v, 0)
    Coordinates,  // the corner coordinates (ShadingInputs::corner_coords)
};

// What a texture is (Texture::kind).
enum class TextureKind : std::uint8_t {
    Image,    // an Image Texture node's pixels
    Checker,  // the Checker Texture (procedural.h)
    Noise,    // the Noise Texture: 3D fBm (procedural.h)
    Gradient,  // the Gradient Texture (procedural.h)
    Voronoi,   // the Voronoi Texture: 3D F1 or F2 (procedural.h)
    Wave,      // the Wave Texture (procedural.h)
    Brick,     // the Brick Texture (procedural.h)
};

struct Texture {
    TextureKind kind = TextureKind::Image;
    // Procedural textures: the node's output, Fac (grey) or else Color; the Checker's two
    // colours and Scale; the Noise's settings.
    bool fac_output = false;
    Vec3f checker_color1{0.8f, 0.8f, 0.8f}, checker_color2{0.2f, 0.2f, 0.2f};
    float checker_scale = 5.0f;
    procedural::NoiseSettings noise;
    procedural::GradientType gradient = procedural::GradientType::Linear;
    procedural::VoronoiSettings voronoi;  // fac_output: its Distance
    procedural::WaveSettings wave;
    procedural::BrickSettings brick;

    std::uint32_t width = 0, height = 0;
    std::vector<Vec3f> texels;  // rows bottom-up (Blender's image.pixels order)
    TextureExtension extension = TextureExtension::Repeat;
    TextureInterpolation interpolation = TextureInterpolation::Linear;
    bool srgb = false;  // texels are sRGB-encoded: decode the interpolated value
    // What the texture is read at: the point of its source (the UV map's (u, v, 0), or the
    // corner coordinates: Texture Coordinate's Generated or Object), moved by `transform`
    // (3 x 4, row-major): the Mapping and Vector Math nodes before the texture node act on
    // that vector affinely, so any chain of them is this one map. An image reads x and y.
    TextureSource source = TextureSource::Uv;
    std::array<double, 12> transform{1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0};
    bool transformed = false;  // transform is not the identity
    // The colour and math nodes between the image and the input (texture_ops.h), applied
    // in order to each decoded lookup.
    std::vector<TextureOp> ops;
    // Set by prepare(): every texel is grey (r == g == b, as a greyscale image or an
    // image's alpha channel is handed over), so scalar() is the red channel exactly and a
    // texel of 1 is exactly 1 (luminance weights round to a sum just below it).
    bool grey = false;
    // Set by prepare(): bounds on every value scalar() and, per channel, sample() can
    // return (what a render plan and the emitters' power need without looking at each hit).
    float scalar_low = 0.0f, scalar_high = 0.0f;
    Vec3f color_low{0.0f}, color_high{0.0f};

    // Derives grey and the scalar bounds from the texels (or the pattern's range).
    void prepare() {
        if (kind != TextureKind::Image) {
            prepare_procedural();
        } else {
            prepare_image();
        }
        if (!ops.empty()) bound_ops();
        scalar_low = to_scalar(color_low);
        scalar_high = to_scalar(color_high);
    }

    void prepare_procedural() {
        if (kind == TextureKind::Checker) {
            // Fac is 0 or 1; Color one of the two.
            color_low = fac_output ? Vec3f(0.0f) : vmin(checker_color1, checker_color2);
            color_high = fac_output ? Vec3f(1.0f) : vmax(checker_color1, checker_color2);
            grey = fac_output || (is_grey(checker_color1) && is_grey(checker_color2));
            return;
        }
        if (kind == TextureKind::Gradient || kind == TextureKind::Wave) {  // Fac and Color alike: grey in [0, 1]
            color_low = Vec3f(0.0f);
            // The triangle profile reaches 2 where float rounds t + 1/2 up past an odd t
            // (phases from 2^23 on), as in Cycles.
            const bool triangle = kind == TextureKind::Wave && wave.profile == procedural::WaveProfile::Triangle;
            color_high = Vec3f(triangle ? 2.0f : 1.0f);
            grey = true;
            return;
        }
        if (kind == TextureKind::Brick) {  // Fac in [0, 1]; Color a blend of the three colours
            const auto& b = brick;
            color_low = fac_output ? Vec3f(0.0f) : vmin(vmin(b.color1, b.color2), b.mortar);
            color_high = fac_output ? Vec3f(1.0f) : vmax(vmax(b.color1, b.color2), b.mortar);
            grey = fac_output || (is_grey(b.color1) && is_grey(b.color2) && is_grey(b.mortar));
            return;
        }
        if (kind == TextureKind::Voronoi) {
            float distance_bound, color_bound;
            procedural::voronoi_bounds(voronoi, distance_bound, color_bound);
            color_low = Vec3f(0.0f);
            color_high = Vec3f(fac_output ? distance_bound : color_bound);
            grey = fac_output;
            return;
        }
        float low, high;
        procedural::noise_type_bounds(noise, low, high);
        color_low = Vec3f(low);
        color_high = Vec3f(high);
        grey = fac_output;
    }

    void prepare_image() {
        grey = true;
        constexpr float kInf = std::numeric_limits<float>::infinity();
        Vec3f low{kInf, kInf, kInf}, high{-kInf, -kInf, -kInf};
        for (const Vec3f& t : texels) {
            grey = grey && is_grey(t);
            low = vmin(low, t);
            high = vmax(high, t);
        }
        // Interpolation stays within each channel's bounds, the sRGB decoding keeps their
        // order, and Clip is black outside the image.
        if (extension == TextureExtension::Clip) {
            low = vmin(low, Vec3f{0.0f, 0.0f, 0.0f});
            high = vmax(high, Vec3f{0.0f, 0.0f, 0.0f});
        }
        color_low = decoded(low);
        color_high = decoded(high);
    }

    // Carries color_low/high and grey through the ops. A value past float on the way (huge
    // texels scaled up) is 0 in the end (apply_texture_ops): where a bound leaves float,
    // the bounds become all of float.
    void bound_ops() {
        bool finite = true;
        for (const TextureOp& op : ops) {
            op.bound(color_low, color_high, grey);
            finite = finite && all_finite(color_low) && all_finite(color_high);
        }
        if (!finite) {
            constexpr float kMax = std::numeric_limits<float>::max();
            color_low = Vec3f(-kMax);
            color_high = Vec3f(kMax);
            grey = false;
        }
    }

    Vec3f decoded(const Vec3f& c) const {
        return srgb ? Vec3f{srgb_to_linear(c.x), srgb_to_linear(c.y), srgb_to_linear(c.z)} : c;
    }
    float to_scalar(const Vec3f& c) const { return grey ? c.x : dot(c, kLuminanceWeights); }

    // `p` (a point of the source) moved by the transform.
    TexturePoint mapped(const TexturePoint& p) const {
        if (!transformed) return p;
        const auto& m = transform;
        return {m[0] * p.x + m[1] * p.y + m[2] * p.z + m[3], m[4] * p.x + m[5] * p.y + m[6] * p.z + m[7],
                m[8] * p.x + m[9] * p.y + m[10] * p.z + m[11]};
    }

    // The value at source point `p`: the image's (or the pattern's), then the ops'.
    Vec3f sample(const TexturePoint& p) const {
        const TexturePoint q = mapped(p);
        const Vec3f c = kind == TextureKind::Image ? lookup(q.x, q.y) : pattern(q);
        return ops.empty() ? c : apply_texture_ops(ops, c);
    }

    // A procedural texture's output at (mapped) point `q`, in float as Cycles computes it.
    Vec3f pattern(const TexturePoint& q) const {
        const Vec3f p{static_cast<float>(q.x), static_cast<float>(q.y), static_cast<float>(q.z)};
        if (kind == TextureKind::Checker) {
            const float f = procedural::checker(p * checker_scale);
            if (fac_output) return Vec3f(f);
            return f == 1.0f ? checker_color1 : checker_color2;
        }
        if (kind == TextureKind::Gradient) return Vec3f(procedural::gradient_texture(p, gradient));
        if (kind == TextureKind::Wave) return Vec3f(procedural::wave_texture(p, wave));
        if (kind == TextureKind::Brick) return procedural::brick_texture(p, brick, fac_output);
        if (kind == TextureKind::Voronoi) {
            const procedural::VoronoiOctave v = procedural::voronoi_texture(p, voronoi);
            return fac_output ? Vec3f(v.distance) : v.color;
        }
        return procedural::noise_texture(p, noise, !fac_output);
    }
    // The value on a factor input at `p`.
    float scalar(const TexturePoint& p) const { return to_scalar(sample(p)); }

    // A step of barycentric coordinates for derivatives of the value on a triangle whose
    // source points change by d1 and d2 along its two barycentric directions: a sixteenth
    // of a texel there (so a bilinear image's slope is that of the cell the point lies in),
    // or 0 where neither moves the image (a constant value: no slope).
    // A pattern's finest feature: the Noise's last octave, the Checker's cell.
    double derivative_step(const TexturePoint& d1, const TexturePoint& d2) const {
        constexpr double kStepsPerFeature = 16.0;
        const bool image = kind == TextureKind::Image;
        const auto span = [&](const TexturePoint& d) {
            TexturePoint q = d;
            if (transformed) {  // the linear part only: a difference of points
                const auto& m = transform;
                q = {m[0] * d.x + m[1] * d.y + m[2] * d.z, m[4] * d.x + m[5] * d.y + m[6] * d.z,
                     m[8] * d.x + m[9] * d.y + m[10] * d.z};
            }
            return std::max({std::fabs(q.x), std::fabs(q.y), image ? 0.0 : std::fabs(q.z)});
        };
        const double longest = std::max(span(d1), span(d2));
        if (!(longest > 0.0) || !std::isfinite(longest)) return 0.0;
        double features = 1.0;  // per unit of the texture's (mapped) coordinates
        if (image) {
            features = std::max(width, height);
        } else if (kind == TextureKind::Checker) {
            features = std::fabs(checker_scale);
        } else if (kind == TextureKind::Gradient) {
            features = 1.0;  // smooth over a unit of its coordinates
        } else if (kind == TextureKind::Brick) {
            // The mortar's width, the finest feature.
            features = std::fabs(brick.scale) / std::max(std::fabs(brick.mortar_size), 1e-6f);
        } else if (kind == TextureKind::Wave) {
            // 20 radians per unit; the distortion's noise up to its eighth octave.
            features = std::fabs(wave.scale) * 20.0 / (2.0 * 3.14159265358979323846);
            if (wave.distortion != 0.0f) {
                // The phase moves with the noise times Distortion.
                const double octaves = std::min(std::floor(static_cast<double>(wave.detail)) + 1.0, 8.0);
                features = std::max(features, std::fabs(wave.scale * wave.detail_scale) * std::pow(2.0, octaves) *
                                                  std::max(1.0, static_cast<double>(std::fabs(wave.distortion))));
            }
        } else if (kind == TextureKind::Voronoi) {
            constexpr double kFinestOctave = 8.0;  // as the Noise's below
            const double octaves = std::min(std::ceil(static_cast<double>(voronoi.detail)), kFinestOctave);
            features = std::fabs(voronoi.scale) * std::pow(std::max(std::fabs(voronoi.lacunarity), 1.0f), octaves);
        } else {
            // Octaves past the eighth are left out of the step: finer ones sit within a few
            // float roundings of the point (their slopes would be rounding), and Cycles'
            // differences a tenth of a pixel long blur them anyway.
            constexpr double kFinestOctave = 8.0;
            const double octaves = std::min(std::floor(noise.detail) + 1.0, kFinestOctave);
            features = std::fabs(noise.scale) * std::pow(std::max(std::fabs(noise.lacunarity), 1.0f), octaves);
        }
        if (!(features > 0.0) || !std::isfinite(features)) return 0.0;
        return 1.0 / (kStepsPerFeature * features * longest);
    }

    static float srgb_to_linear(float c) {
        return c <= 0.04045f ? c * (1.0f / 12.92f) : std::pow((c + 0.055f) * (1.0f / 1.055f), 2.4f);
    }

    const Vec3f& texel(std::int64_t x, std::int64_t y) const {
        return texels[static_cast<std::size_t>(y) * width + static_cast<std::size_t>(x)];
    }

    // Integer texel coordinate wrapped or clamped into the image; -1 when Clip leaves it out.
    std::int64_t resolve(std::int64_t i, std::uint32_t size) const {
        const auto n = static_cast<std::int64_t>(size);
        switch (extension) {
            case TextureExtension::Repeat: return ((i % n) + n) % n;
            case TextureExtension::Extend: return std::clamp<std::int64_t>(i, 0, n - 1);
            case TextureExtension::Clip: return i < 0 || i >= n ? -1 : i;
            case TextureExtension::Mirror: {
                const std::int64_t m = ((i % (2 * n)) + 2 * n) % (2 * n);
                return m < n ? m : 2 * n - 1 - m;
            }
        }
        return 0;
    }

    // Cycles' cubic B-spline weights of the four texels around a point `t` past the second
    // (non-negative and adding up to 1: the value stays within the texels' range).
    static std::array<double, 4> cubic_weights(double t) {
        return {(((-1.0 / 6.0) * t + 0.5) * t - 0.5) * t + 1.0 / 6.0, ((0.5 * t - 1.0) * t) * t + 2.0 / 3.0,
                ((-0.5 * t + 0.5) * t + 0.5) * t + 1.0 / 6.0, (1.0 / 6.0) * t * t * t};
    }

    // The B-spline over texels ix - 1 .. ix + 2 and iy - 1 .. iy + 2 (a texel Clip leaves
    // out is black), in double.
    Vec3f cubic(std::int64_t ix, std::int64_t iy, double fx, double fy) const {
        const std::array<double, 4> wx = cubic_weights(fx), wy = cubic_weights(fy);
        double sum[3] = {0.0, 0.0, 0.0};
        for (int j = 0; j < 4; ++j) {
            const std::int64_t ty = resolve(iy + j - 1, height);
            if (ty < 0) continue;
            for (int i = 0; i < 4; ++i) {
                const std::int64_t tx = resolve(ix + i - 1, width);
                if (tx < 0) continue;
                const Vec3f& t = texel(tx, ty);
                const double w = wx[static_cast<std::size_t>(i)] * wy[static_cast<std::size_t>(j)];
                sum[0] += w * t.x;
                sum[1] += w * t.y;
                sum[2] += w * t.z;
            }
        }
        // The weights' double roundings are far below float's: the value rounds into the
        // texels' range (uniform texels give theirs exactly), so prepare()'s bounds hold.
        return {static_cast<float>(sum[0]), static_cast<float>(sum[1]), static_cast<float>(sum[2])};
    }

    // The image's decoded value at image coordinates (u, v).
    Vec3f lookup(double u, double v) const {
        if (texels.empty()) return {0.0f, 0.0f, 0.0f};
        double fu = u, fv = v;
        // A UV past float (interpolated from huge ones, or mapped there) reads the first
        // texel: any texel keeps the value within the bounds prepare() states.
        if (!std::isfinite(fu) || !std::isfinite(fv)) fu = fv = 0.0;
        // Clip is black outside the image; Cubic's taps reach up to two texels past it, as
        // Cycles' do (its cubic lookup cuts only where no tap is inside).
        if (extension == TextureExtension::Clip && interpolation != TextureInterpolation::Cubic &&
            (fu < 0.0 || fu > 1.0 || fv < 0.0 || fv > 1.0)) {
            return {0.0f, 0.0f, 0.0f};
        }
        // Two images' widths away every tap is outside (black), whatever the image's size;
        // cut there, which also keeps the texel index below far inside an integer.
        if (extension == TextureExtension::Clip && (fu < -2.0 || fu > 3.0 || fv < -2.0 || fv > 3.0)) {
            return {0.0f, 0.0f, 0.0f};
        }
        // Wrap first in double: a UV of 1e6 keeps its fraction; texel centres sit at +0.5.
        if (extension == TextureExtension::Repeat) {
            fu -= std::floor(fu);
            fv -= std::floor(fv);
        } else if (extension == TextureExtension::Mirror) {
            // Over one period of two copies, the second mirrored (resolve mirrors it).
            fu -= 2.0 * std::floor(fu * 0.5);
            fv -= 2.0 * std::floor(fv * 0.5);
        } else if (extension == TextureExtension::Extend) {
            // Past the edge every point reads the edge texels; kept near, so the texel
            // index below stays far inside an integer.
            fu = std::clamp(fu, -1.0, 2.0);
            fv = std::clamp(fv, -1.0, 2.0);
        }
        if (interpolation == TextureInterpolation::Closest) {
            const std::int64_t tx = resolve(static_cast<std::int64_t>(std::floor(fu * width)), width);
            const std::int64_t ty = resolve(static_cast<std::int64_t>(std::floor(fv * height)), height);
            return decoded(tx < 0 || ty < 0 ? Vec3f{0.0f, 0.0f, 0.0f} : texel(tx, ty));
        }
        const double x = fu * width - 0.5, y = fv * height - 0.5;
        const double x0 = std::floor(x), y0 = std::floor(y);
        const double fx = x - x0, fy = y - y0;
        const std::int64_t ix = static_cast<std::int64_t>(x0), iy = static_cast<std::int64_t>(y0);
        if (interpolation == TextureInterpolation::Cubic) return decoded(cubic(ix, iy, fx, fy));
        // A texel Clip leaves out is black.
        const auto at = [&](std::int64_t dx, std::int64_t dy) {
            const std::int64_t tx = resolve(ix + dx, width), ty = resolve(iy + dy, height);
            return tx < 0 || ty < 0 ? Vec3f{0.0f, 0.0f, 0.0f} : texel(tx, ty);
        };
        // As steps from one texel toward the next (a + (b - a) f) rather than a weighted
        // sum, whose weights need not add up to exactly 1 in float: where the texels
        // agree the value is theirs exactly, so an image of opaque texels on Alpha is
        // opaque, not 1 - 2^-24. In double, where b - a of finite floats cannot overflow.
        struct Texel3d {
            double x, y, z;
        };
        const auto widen = [](const Vec3f& t) { return Texel3d{t.x, t.y, t.z}; };
        const auto lerp = [](const Texel3d& a, const Texel3d& b, double f) {
            return Texel3d{a.x + (b.x - a.x) * f, a.y + (b.y - a.y) * f, a.z + (b.z - a.z) * f};
        };
        const Texel3d row0 = lerp(widen(at(0, 0)), widen(at(1, 0)), fx);
        const Texel3d row1 = lerp(widen(at(0, 1)), widen(at(1, 1)), fx);
        const Texel3d mixed = lerp(row0, row1, fy);
        const Vec3f sum{static_cast<float>(mixed.x), static_cast<float>(mixed.y), static_cast<float>(mixed.z)};
        return decoded(sum);
    }
};

}  // namespace tandem
