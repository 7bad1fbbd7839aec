// Image textures on the base colour: RGB texels looked up by UV with Blender's Image
// Texture node conventions (bilinear "Linear" interpolation, texel centres at
// (i + 0.5) / width, v = 0 at the bottom row; extension Repeat, Extend or Clip).
// sRGB-encoded images (8-bit sRGB files) are decoded after interpolation, as Cycles does
// (svm_image.h: interpolate, then color_srgb_to_linear), so its renders and Tandem's agree.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "../core/vec.h"

namespace tandem {

enum class TextureExtension : std::uint8_t {
    Repeat,  // tile the image (Blender's default)
    Extend,  // repeat the edge texels outside [0, 1]
    Clip,    // black outside [0, 1]
};

struct Texture {
    std::uint32_t width = 0, height = 0;
    std::vector<Vec3f> texels;  // rows bottom-up (Blender's image.pixels order)
    TextureExtension extension = TextureExtension::Repeat;
    bool srgb = false;  // texels are sRGB-encoded: decode the interpolated value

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
        }
        return 0;
    }

    Vec3f sample(float u, float v) const {
        if (texels.empty() || !std::isfinite(u) || !std::isfinite(v)) return {0.0f, 0.0f, 0.0f};
        if (extension == TextureExtension::Clip && (u < 0.0f || u > 1.0f || v < 0.0f || v > 1.0f)) {
            return {0.0f, 0.0f, 0.0f};
        }
        // Wrap first in double: a UV of 1e6 keeps its fraction; texel centres sit at +0.5.
        double fu = static_cast<double>(u), fv = static_cast<double>(v);
        if (extension == TextureExtension::Repeat) {
            fu -= std::floor(fu);
            fv -= std::floor(fv);
        }
        const double x = fu * width - 0.5, y = fv * height - 0.5;
        const double x0 = std::floor(x), y0 = std::floor(y);
        const auto fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
        const std::int64_t ix = static_cast<std::int64_t>(x0), iy = static_cast<std::int64_t>(y0);
        Vec3f sum{0.0f, 0.0f, 0.0f};
        for (int dy = 0; dy < 2; ++dy) {
            for (int dx = 0; dx < 2; ++dx) {
                const std::int64_t tx = resolve(ix + dx, width), ty = resolve(iy + dy, height);
                if (tx < 0 || ty < 0) continue;
                const float w = (dx ? fx : 1.0f - fx) * (dy ? fy : 1.0f - fy);
                sum = sum + texel(tx, ty) * w;
            }
        }
        if (srgb) return {srgb_to_linear(sum.x), srgb_to_linear(sum.y), srgb_to_linear(sum.z)};
        return sum;
    }
};

}  // namespace tandem
