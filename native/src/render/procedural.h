// Procedural textures as Cycles evaluates them, so that a material using one renders the
// same pattern in Tandem: the Checker Texture (svm_checker) and the Noise Texture's 3D
// fractal Brownian motion of Perlin noise (svm_node_tex_noise, noise_fbm, perlin_3d), with
// its distortion and colour output. Perlin noise's lattice gradients come from Bob
// Jenkins' lookup3 hash of the cell, as in Cycles (util/hash.h); everything is in float,
// in Cycles' order of operations.
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>

#include "../core/vec.h"

namespace tandem {

namespace procedural {

constexpr std::uint32_t rotate(std::uint32_t x, int k) { return (x << k) | (x >> (32 - k)); }

// lookup3's final mix of (a, b, c); its result is c.
constexpr std::uint32_t lookup3_final(std::uint32_t a, std::uint32_t b, std::uint32_t c) {
    c ^= b;
    c -= rotate(b, 14);
    a ^= c;
    a -= rotate(c, 11);
    b ^= a;
    b -= rotate(a, 25);
    c ^= b;
    c -= rotate(b, 16);
    a ^= c;
    a -= rotate(c, 4);
    b ^= a;
    b -= rotate(a, 14);
    c ^= b;
    c -= rotate(b, 24);
    return c;
}

// lookup3 of one, two and three 32-bit keys (the seed counts the keys: 0xdeadbeef + 4 n + 13).
constexpr std::uint32_t hash1(std::uint32_t x) {
    constexpr std::uint32_t seed = 0xdeadbeefu + (1u << 2) + 13u;
    return lookup3_final(seed + x, seed, seed);
}
constexpr std::uint32_t hash2(std::uint32_t x, std::uint32_t y) {
    constexpr std::uint32_t seed = 0xdeadbeefu + (2u << 2) + 13u;
    return lookup3_final(seed + x, seed + y, seed);
}
constexpr std::uint32_t hash3(std::uint32_t x, std::uint32_t y, std::uint32_t z) {
    constexpr std::uint32_t seed = 0xdeadbeefu + (3u << 2) + 13u;
    return lookup3_final(seed + x, seed + y, seed + z);
}

// A hash of a float pair's bits to [0, 1] (Cycles' hash_float2_to_float).
inline float hash_to_unit(float x, float y) {
    return static_cast<float>(hash2(std::bit_cast<std::uint32_t>(x), std::bit_cast<std::uint32_t>(y))) *
           (1.0f / static_cast<float>(0xFFFFFFFFu));
}

// The offset in [100, 200]^3 that seeds one of the noise's extra evaluations (distortion
// and the colour's second and third channels): Cycles' random_float3_offset.
inline Vec3f seed_offset(float seed) {
    return {100.0f + hash_to_unit(seed, 0.0f) * 100.0f, 100.0f + hash_to_unit(seed, 1.0f) * 100.0f,
            100.0f + hash_to_unit(seed, 2.0f) * 100.0f};
}

inline float fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }

// The gradient of lattice point `hash` dotted with the offset (x, y, z) to it: one of the
// twelve edge directions of a cube (Perlin's improved noise), as Cycles' grad3 picks them.
inline float gradient(std::uint32_t hash, float x, float y, float z) {
    const std::uint32_t h = hash & 15u;
    const float u = h < 8 ? x : y;
    const float vt = (h == 12 || h == 14) ? x : z;
    const float v = h < 4 ? y : vt;
    return ((h & 1u) ? -u : u) + ((h & 2u) ? -v : v);
}

// Cycles' mix (the form its SSE kernels blend the lattice corners with, too).
inline float lerp(float a, float b, float t) { return a + t * (b - a); }

// Perlin noise at (x, y, z), roughly in [-1, 1] (each corner term is at most 2 in size).
inline float perlin(float x, float y, float z) {
    const float fx0 = std::floor(x), fy0 = std::floor(y), fz0 = std::floor(z);
    // Within +-1e5 (snoise's wrap), so the cells fit an int.
    const auto cx = static_cast<std::uint32_t>(static_cast<std::int32_t>(fx0));
    const auto cy = static_cast<std::uint32_t>(static_cast<std::int32_t>(fy0));
    const auto cz = static_cast<std::uint32_t>(static_cast<std::int32_t>(fz0));
    const float fx = x - fx0, fy = y - fy0, fz = z - fz0;
    const float u = fade(fx), v = fade(fy), w = fade(fz);
    const auto g = [&](std::uint32_t dx, std::uint32_t dy, std::uint32_t dz) {
        return gradient(hash3(cx + dx, cy + dy, cz + dz), fx - static_cast<float>(dx), fy - static_cast<float>(dy),
                        fz - static_cast<float>(dz));
    };
    const float x00 = lerp(g(0, 0, 0), g(1, 0, 0), u), x10 = lerp(g(0, 1, 0), g(1, 1, 0), u);
    const float x01 = lerp(g(0, 0, 1), g(1, 0, 1), u), x11 = lerp(g(0, 1, 1), g(1, 1, 1), u);
    return lerp(lerp(x00, x10, v), lerp(x01, x11, v), w);
}

// Cycles' scale of 3D Perlin noise to about [-1, 1] (OSL's measured 0.9820).
constexpr float kNoiseScale3 = 0.9820f;
// A bound on |signed_noise|: each of perlin's corner terms is at most |u| + |v| <= 2, and
// the blend of them no larger.
constexpr float kSignedNoiseBound = 2.0f * kNoiseScale3;

// Signed noise, wrapped every 1e5 on each axis as Cycles wraps it (so cells fit an int),
// and moved half a cell where the coordinate reaches 1e6 (Cycles 5.0's precision
// correction: float's whole numbers there would put every point on the lattice, where
// Perlin noise is 0); a coordinate past float reads the origin.
inline float signed_noise(Vec3f p) {
    for (int a = 0; a < 3; ++a) {
        if (!std::isfinite(p[a])) {
            p[a] = 0.0f;
            continue;
        }
        const float correction = std::fabs(p[a]) >= 1000000.0f ? 0.5f : 0.0f;
        p[a] = std::fmod(p[a], 100000.0f) + correction;
    }
    return kNoiseScale3 * perlin(p.x, p.y, p.z);
}

// The Noise Texture's inputs (Detail clamped to [0, 15] and Roughness to >= 0, as Cycles).
struct NoiseSettings {
    float scale = 5.0f;
    float detail = 2.0f;
    float roughness = 0.5f;
    float lacunarity = 2.0f;
    float distortion = 0.0f;
    bool normalize = true;
};

// Fractal Brownian motion: octaves of signed noise, each `lacunarity` times finer and
// `roughness` times weaker, the fraction of Detail blending in the last; normalized to
// about [0, 1] by the amplitudes' sum, or their plain sum.
inline float fbm(const Vec3f& p, const NoiseSettings& s) {
    float frequency = 1.0f, amplitude = 1.0f, total_amplitude = 0.0f, sum = 0.0f;
    const int octaves = static_cast<int>(s.detail);
    for (int i = 0; i <= octaves; ++i) {
        sum += signed_noise(p * frequency) * amplitude;
        total_amplitude += amplitude;
        amplitude *= s.roughness;
        frequency *= s.lacunarity;
    }
    const float remainder = s.detail - std::floor(s.detail);
    if (remainder != 0.0f) {
        const float sum2 = sum + signed_noise(p * frequency) * amplitude;
        if (!s.normalize) return lerp(sum, sum2, remainder);
        return lerp(0.5f * sum / total_amplitude + 0.5f, 0.5f * sum2 / (total_amplitude + amplitude) + 0.5f, remainder);
    }
    return s.normalize ? 0.5f * sum / total_amplitude + 0.5f : sum;
}

// The Noise Texture at `co` (before Scale): Fac, and the Color (Fac and two more
// evaluations at seeded offsets) when `color` is wanted.
inline Vec3f noise_texture(const Vec3f& co, const NoiseSettings& s, bool color) {
    Vec3f p = co * s.scale;
    if (s.distortion != 0.0f) {
        p = p + Vec3f{signed_noise(p + seed_offset(0.0f)) * s.distortion,
                      signed_noise(p + seed_offset(1.0f)) * s.distortion,
                      signed_noise(p + seed_offset(2.0f)) * s.distortion};
    }
    // A value past float (amplitudes of a huge Roughness overflowing) is 0, in the bounds.
    const auto finite = [](float v) { return std::isfinite(v) ? v : 0.0f; };
    const float value = finite(fbm(p, s));
    if (!color) return Vec3f(value);
    return {value, finite(fbm(p + seed_offset(3.0f), s)), finite(fbm(p + seed_offset(4.0f), s))};
}

// Bounds on what fbm() returns (each octave's noise within +-kSignedNoiseBound; the
// amplitudes are >= 0).
inline void fbm_bounds(const NoiseSettings& s, float& low, float& high) {
    if (s.normalize) {
        low = 0.5f - 0.5f * kSignedNoiseBound;
        high = 0.5f + 0.5f * kSignedNoiseBound;
        return;
    }
    float amplitude = 1.0f, total = 0.0f;
    for (int i = 0; i <= static_cast<int>(s.detail) + 1; ++i) {
        total += amplitude;
        amplitude *= s.roughness;
    }
    high = kSignedNoiseBound * total;
    // Past float (a huge Roughness): noise_texture gives 0 or any float.
    if (!std::isfinite(high)) high = std::numeric_limits<float>::max();
    low = -high;
}

// Cycles' svm_checker: 1 in the cells of (x + y + z) parity even... its exact rule: the
// parities of x and y agree exactly when that of z is odd; 0 elsewhere. The coordinates
// are nudged off whole numbers as Cycles nudges them.
inline float checker(Vec3f p) {
    int parity[3];
    for (int a = 0; a < 3; ++a) {
        const float nudged = (p[a] + 0.000001f) * 0.999999f;
        // Past an int (or not finite): the cell of the origin, whose parity is 0.
        const float cell = std::floor(nudged);
        const bool fits = cell > -2147483520.0f && cell < 2147483520.0f;
        parity[a] = fits ? std::abs(static_cast<std::int32_t>(cell)) % 2 : 0;
    }
    return ((parity[0] == parity[1]) == (parity[2] != 0)) ? 1.0f : 0.0f;
}

// The Gradient Texture's types (Blender's Gradient Type).
enum class GradientType : std::uint8_t { Linear, Quadratic, Easing, Diagonal, Spherical, QuadraticSphere, Radial };

// Cycles' svm_gradient at p, saturated to [0, 1] as its node stores it.
inline float gradient_texture(const Vec3f& p, GradientType type) {
    float f = 0.0f;
    switch (type) {
        case GradientType::Linear: f = p.x; break;
        case GradientType::Quadratic: {
            const float r = std::max(p.x, 0.0f);
            f = r * r;
            break;
        }
        case GradientType::Easing: {
            const float r = std::min(std::max(p.x, 0.0f), 1.0f);
            const float t = r * r;
            f = 3.0f * t - 2.0f * t * r;
            break;
        }
        case GradientType::Diagonal: f = (p.x + p.y) * 0.5f; break;
        case GradientType::Radial: f = std::atan2(p.y, p.x) / (2.0f * 3.14159265358979323846f) + 0.5f; break;
        case GradientType::Spherical:
        case GradientType::QuadraticSphere: {
            // Biased so a unit vector gives exactly 0 (Cycles' 0.999999).
            const float r = std::max(0.999999f - std::sqrt(p.x * p.x + p.y * p.y + p.z * p.z), 0.0f);
            f = type == GradientType::Spherical ? r : r * r;
            break;
        }
    }
    return f >= 0.0f ? std::min(f, 1.0f) : 0.0f;  // NaN to 0 as well
}

}  // namespace procedural

}  // namespace tandem
