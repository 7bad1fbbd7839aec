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
#include <iterator>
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

// lookup3 of two and three 32-bit keys (the seed counts the keys: 0xdeadbeef + 4 n + 13).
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

// 2D Perlin noise at (x, y): Cycles' perlin_2d, its gradients from lookup3 of two keys
// (grad2: one of eight directions, the second coordinate doubled).
inline float perlin2(float x, float y) {
    const float fx0 = std::floor(x), fy0 = std::floor(y);
    const auto cx = static_cast<std::uint32_t>(static_cast<std::int32_t>(fx0));
    const auto cy = static_cast<std::uint32_t>(static_cast<std::int32_t>(fy0));
    const float fx = x - fx0, fy = y - fy0;
    const float u = fade(fx), v = fade(fy);
    const auto g = [&](std::uint32_t dx, std::uint32_t dy) {
        const std::uint32_t h = hash2(cx + dx, cy + dy) & 7u;
        const float px = fx - static_cast<float>(dx), py = fy - static_cast<float>(dy);
        const float a = h < 4 ? px : py;
        const float b = 2.0f * (h < 4 ? py : px);
        return ((h & 1u) ? -a : a) + ((h & 2u) ? -b : b);
    };
    return lerp(lerp(g(0, 0), g(1, 0), u), lerp(g(0, 1), g(1, 1), u), v);
}

// Cycles' scales of 3D and 2D Perlin noise to about [-1, 1] (OSL's measured 0.9820, 0.6616).
constexpr float kNoiseScale3 = 0.9820f;
constexpr float kNoiseScale2 = 0.6616f;
// Bounds on |signed_noise|: each of perlin's corner terms is at most |u| + |v| <= 2 (in 2D
// |u| + 2 |v| <= 3), and the blend of them no larger.
constexpr float signed_noise_bound(int dimensions) {
    return dimensions == 2 ? 3.0f * kNoiseScale2 : 2.0f * kNoiseScale3;
}

// Signed noise, wrapped every 1e5 on each axis as Cycles wraps it (so cells fit an int),
// and moved half a cell where the coordinate reaches 1e6 (Cycles 5.0's precision
// correction: float's whole numbers there would put every point on the lattice, where
// Perlin noise is 0); a coordinate past float reads the origin.
inline float signed_noise(Vec3f p, int dimensions = 3) {
    for (int a = 0; a < dimensions; ++a) {
        if (!std::isfinite(p[a])) {
            p[a] = 0.0f;
            continue;
        }
        const float correction = std::fabs(p[a]) >= 1000000.0f ? 0.5f : 0.0f;
        p[a] = std::fmod(p[a], 100000.0f) + correction;
    }
    if (dimensions == 2) return kNoiseScale2 * perlin2(p.x, p.y);
    return kNoiseScale3 * perlin(p.x, p.y, p.z);
}

// The Noise Texture's types (Blender's Noise Type).
enum class NoiseType : std::uint8_t { Fbm, Multifractal, HybridMultifractal, RidgedMultifractal, HeteroTerrain };

// The Noise Texture's inputs (Detail clamped to [0, 15] and Roughness to >= 0, as Cycles).
struct NoiseSettings {
    NoiseType type = NoiseType::Fbm;
    float scale = 5.0f;
    float detail = 2.0f;
    float roughness = 0.5f;
    float lacunarity = 2.0f;
    float distortion = 0.0f;
    float offset = 0.0f;  // the multifractal types'
    float gain = 1.0f;
    bool normalize = true;  // fBm's
    int dimensions = 3;     // 3, or 2: the noise of (x, y)
};

// Fractal Brownian motion: octaves of signed noise, each `lacunarity` times finer and
// `roughness` times weaker, the fraction of Detail blending in the last; normalized to
// about [0, 1] by the amplitudes' sum, or their plain sum.
inline float fbm(const Vec3f& p, const NoiseSettings& s) {
    float frequency = 1.0f, amplitude = 1.0f, total_amplitude = 0.0f, sum = 0.0f;
    const int octaves = static_cast<int>(s.detail);
    for (int i = 0; i <= octaves; ++i) {
        sum += signed_noise(p * frequency, s.dimensions) * amplitude;
        total_amplitude += amplitude;
        amplitude *= s.roughness;
        frequency *= s.lacunarity;
    }
    const float remainder = s.detail - std::floor(s.detail);
    if (remainder != 0.0f) {
        const float sum2 = sum + signed_noise(p * frequency, s.dimensions) * amplitude;
        if (!s.normalize) return lerp(sum, sum2, remainder);
        return lerp(0.5f * sum / total_amplitude + 0.5f, 0.5f * sum2 / (total_amplitude + amplitude) + 0.5f, remainder);
    }
    return s.normalize ? 0.5f * sum / total_amplitude + 0.5f : sum;
}

// Cycles' noise_multi_fractal: a product of octaves.
inline float multi_fractal(Vec3f p, const NoiseSettings& s) {
    float value = 1.0f, power = 1.0f;
    for (int i = 0; i <= static_cast<int>(s.detail); ++i) {
        value *= power * signed_noise(p, s.dimensions) + 1.0f;
        power *= s.roughness;
        p = p * s.lacunarity;
    }
    const float remainder = s.detail - std::floor(s.detail);
    if (remainder != 0.0f) value *= remainder * power * signed_noise(p, s.dimensions) + 1.0f;
    return value;
}

// Cycles' noise_hetero_terrain: octaves scaled by the value so far.
inline float hetero_terrain(Vec3f p, const NoiseSettings& s) {
    float power = s.roughness;
    float value = s.offset + signed_noise(p, s.dimensions);
    p = p * s.lacunarity;
    for (int i = 1; i <= static_cast<int>(s.detail); ++i) {
        value += (signed_noise(p, s.dimensions) + s.offset) * power * value;
        power *= s.roughness;
        p = p * s.lacunarity;
    }
    const float remainder = s.detail - std::floor(s.detail);
    if (remainder != 0.0f) value += remainder * ((signed_noise(p, s.dimensions) + s.offset) * power * value);
    return value;
}

// Cycles' noise_hybrid_multi_fractal: octaves weighted by the ones before, while the
// weight lasts.
inline float hybrid_multi_fractal(Vec3f p, const NoiseSettings& s) {
    float power = 1.0f, value = 0.0f, weight = 1.0f;
    for (int i = 0; weight > 0.001f && i <= static_cast<int>(s.detail); ++i) {
        weight = std::min(weight, 1.0f);
        const float signal = (signed_noise(p, s.dimensions) + s.offset) * power;
        power *= s.roughness;
        value += weight * signal;
        weight *= s.gain * signal;
        p = p * s.lacunarity;
    }
    const float remainder = s.detail - std::floor(s.detail);
    if (remainder != 0.0f && weight > 0.001f) {
        weight = std::min(weight, 1.0f);
        value += remainder * weight * ((signed_noise(p, s.dimensions) + s.offset) * power);
    }
    return value;
}

// Cycles' noise_ridged_multi_fractal: squared ridges of |noise|, each weighted by the last.
inline float ridged_multi_fractal(Vec3f p, const NoiseSettings& s) {
    float power = s.roughness;
    float signal = s.offset - std::fabs(signed_noise(p, s.dimensions));
    signal *= signal;
    float value = signal;
    for (int i = 1; i <= static_cast<int>(s.detail); ++i) {
        p = p * s.lacunarity;
        const float product = signal * s.gain;
        const float weight = product >= 0.0f ? std::min(product, 1.0f) : 0.0f;  // saturate, NaN to 0
        signal = s.offset - std::fabs(signed_noise(p, s.dimensions));
        signal *= signal;
        signal *= weight;
        value += signal * power;
        power *= s.roughness;
    }
    return value;
}

// The Noise's type at p (after Scale and distortion): Cycles' noise_select.
inline float noise_of_type(const Vec3f& p, const NoiseSettings& s) {
    switch (s.type) {
        case NoiseType::Fbm: return fbm(p, s);
        case NoiseType::Multifractal: return multi_fractal(p, s);
        case NoiseType::HybridMultifractal: return hybrid_multi_fractal(p, s);
        case NoiseType::RidgedMultifractal: return ridged_multi_fractal(p, s);
        case NoiseType::HeteroTerrain: return hetero_terrain(p, s);
    }
    return 0.0f;
}

// The Noise Texture at `co` (before Scale): Fac, and the Color (Fac and two more
// evaluations at seeded offsets) when `color` is wanted.
inline Vec3f noise_texture(const Vec3f& co, const NoiseSettings& s, bool color) {
    const bool flat = s.dimensions == 2;
    Vec3f p = co * s.scale;
    if (flat) p.z = 0.0f;
    // Cycles' random_float2_offset: the 3D offsets' first two components, z unused.
    const auto offset = [&](float seed) {
        Vec3f o = seed_offset(seed);
        if (flat) o.z = 0.0f;
        return o;
    };
    if (s.distortion != 0.0f) {
        const int d = s.dimensions;
        p = p + Vec3f{signed_noise(p + offset(0.0f), d) * s.distortion, signed_noise(p + offset(1.0f), d) * s.distortion,
                      flat ? 0.0f : signed_noise(p + offset(2.0f), d) * s.distortion};
    }
    // A value past float (amplitudes of a huge Roughness overflowing) is 0, in the bounds.
    const auto finite = [](float v) { return std::isfinite(v) ? v : 0.0f; };
    const float value = finite(noise_of_type(p, s));
    if (!color) return Vec3f(value);
    // The colour's seeds follow the distortion's: 3 and 4 in 3D, 2 and 3 in 2D.
    const float first = flat ? 2.0f : 3.0f;
    return {value, finite(noise_of_type(p + offset(first), s)), finite(noise_of_type(p + offset(first + 1.0f), s))};
}

inline void fbm_bounds(const NoiseSettings& s, float& low, float& high);

// A closed range of reals, for the bounds of the multifractal types.
struct Interval {
    double lo, hi;
};
inline Interval operator+(Interval a, Interval b) { return {a.lo + b.lo, a.hi + b.hi}; }
inline Interval operator+(Interval a, double b) { return {a.lo + b, a.hi + b}; }
inline Interval operator*(Interval a, Interval b) {
    const double p[4] = {a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi};
    return {std::min({p[0], p[1], p[2], p[3]}), std::max({p[0], p[1], p[2], p[3]})};
}
inline Interval operator*(Interval a, double b) { return a * Interval{b, b}; }

// Bounds on noise_of_type: the same recurrences over intervals (the noise within
// +-signed_noise_bound; a weight within [0, 1]), widened past their roundings.
inline void noise_type_bounds(const NoiseSettings& s, float& low, float& high) {
    const double bound = signed_noise_bound(s.dimensions);
    const Interval noise{-bound, bound};
    const int octaves = static_cast<int>(s.detail);
    const double remainder = s.detail - std::floor(s.detail);
    const double r = s.roughness;
    Interval value{0.0, 0.0};
    switch (s.type) {
        case NoiseType::Fbm: fbm_bounds(s, low, high); return;
        case NoiseType::Multifractal: {
            value = {1.0, 1.0};
            double power = 1.0;
            for (int i = 0; i <= octaves; ++i, power *= r) value = value * (noise * power + 1.0);
            if (remainder != 0.0) value = value * (noise * (remainder * power) + 1.0);
            break;
        }
        case NoiseType::HeteroTerrain: {
            value = noise + static_cast<double>(s.offset);
            double power = r;
            // value + n p value is value (1 + n p) at each point.
            for (int i = 1; i <= octaves; ++i, power *= r) value = value * ((noise + s.offset) * power + 1.0);
            if (remainder != 0.0) value = value * ((noise + s.offset) * (remainder * power) + 1.0);
            break;
        }
        case NoiseType::HybridMultifractal: {
            double power = 1.0;
            const Interval weight{0.0, 1.0};
            for (int i = 0; i <= octaves; ++i, power *= r) {
                const Interval signal = (noise + s.offset) * power;
                value = value + (weight * signal);
            }
            if (remainder != 0.0) value = value + weight * ((noise + s.offset) * power) * remainder;
            break;
        }
        case NoiseType::RidgedMultifractal: {
            const Interval ridge{s.offset - bound, s.offset};
            const double a = ridge.lo * ridge.lo, b = ridge.hi * ridge.hi;
            const Interval squared{ridge.lo <= 0.0 && ridge.hi >= 0.0 ? 0.0 : std::min(a, b), std::max(a, b)};
            value = squared;
            double power = r;
            for (int i = 1; i <= octaves; ++i, power *= r) value = value + Interval{0.0, squared.hi} * power;
            break;
        }
    }
    const double margin = 1e-4 * std::max(std::fabs(value.lo), std::fabs(value.hi)) + 1e-6;
    const double lo = value.lo - margin, hi = value.hi + margin;
    constexpr double kMax = std::numeric_limits<float>::max();
    const bool finite = std::isfinite(lo) && std::isfinite(hi) && lo > -kMax && hi < kMax;
    // Past float: noise_texture gives 0 there or any float.
    low = finite ? static_cast<float>(std::min(lo, 0.0)) : -std::numeric_limits<float>::max();
    high = finite ? static_cast<float>(std::max(hi, 0.0)) : std::numeric_limits<float>::max();
}

// Bounds on what fbm() returns (each octave's noise within +-signed_noise_bound; the
// amplitudes are >= 0).
inline void fbm_bounds(const NoiseSettings& s, float& low, float& high) {
    if (s.normalize) {
        low = 0.5f - 0.5f * signed_noise_bound(s.dimensions);
        high = 0.5f + 0.5f * signed_noise_bound(s.dimensions);
        return;
    }
    float amplitude = 1.0f, total = 0.0f;
    for (int i = 0; i <= static_cast<int>(s.detail) + 1; ++i) {
        total += amplitude;
        amplitude *= s.roughness;
    }
    high = signed_noise_bound(s.dimensions) * total;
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

// The Voronoi Texture (3D; Cycles' voronoi_f1, voronoi_f2 and fractal_voronoi_x_fx): the
// distance from a point to the nearest (F1) or second nearest (F2) of one jittered
// feature point per unit cell, and that cell's colour, over octaves as the Noise's.
enum class VoronoiFeature : std::uint8_t { F1, F2 };
enum class VoronoiMetric : std::uint8_t { Euclidean, Manhattan, Chebychev, Minkowski };

struct VoronoiSettings {
    float scale = 5.0f;
    float detail = 0.0f;      // clamped to [0, 15]
    float roughness = 0.5f;   // clamped to [0, 1]
    float lacunarity = 2.0f;
    float exponent = 0.5f;    // Minkowski's
    float randomness = 1.0f;  // clamped to [0, 1]
    bool normalize = false;
    VoronoiFeature feature = VoronoiFeature::F1;
    VoronoiMetric metric = VoronoiMetric::Euclidean;
};

// PCG 3D (Cycles' hash_pcg3d_i, in wrapping 32-bit arithmetic) of a cell to [0, 1]^3.
inline Vec3f hash_cell(std::int32_t x, std::int32_t y, std::int32_t z) {
    auto vx = static_cast<std::uint32_t>(x) * 1664525u + 1013904223u;
    auto vy = static_cast<std::uint32_t>(y) * 1664525u + 1013904223u;
    auto vz = static_cast<std::uint32_t>(z) * 1664525u + 1013904223u;
    vx += vy * vz;
    vy += vz * vx;
    vz += vx * vy;
    // An arithmetic shift, as of Cycles' signed ints.
    const auto shift = [](std::uint32_t v) {
        return static_cast<std::uint32_t>(static_cast<std::int32_t>(v) >> 16);
    };
    vx ^= shift(vx);
    vy ^= shift(vy);
    vz ^= shift(vz);
    vx += vy * vz;
    vy += vz * vx;
    vz += vx * vy;
    constexpr float kScale = 1.0f / static_cast<float>(0x7FFFFFFFu);
    return {static_cast<float>(vx & 0x7FFFFFFFu) * kScale, static_cast<float>(vy & 0x7FFFFFFFu) * kScale,
            static_cast<float>(vz & 0x7FFFFFFFu) * kScale};
}

inline float voronoi_distance(const Vec3f& a, const Vec3f& b, const VoronoiSettings& s) {
    const Vec3f d = vabs(a - b);
    switch (s.metric) {
        case VoronoiMetric::Euclidean: return std::sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
        case VoronoiMetric::Manhattan: return d.x + d.y + d.z;
        case VoronoiMetric::Chebychev: return std::max(d.x, std::max(d.y, d.z));
        case VoronoiMetric::Minkowski:
            return std::pow(std::pow(d.x, s.exponent) + std::pow(d.y, s.exponent) + std::pow(d.z, s.exponent),
                            1.0f / s.exponent);
    }
    return 0.0f;
}

// The cheaper distance that orders points as voronoi_distance does (Cycles' bound form).
inline float voronoi_order(const Vec3f& a, const Vec3f& b, const VoronoiSettings& s) {
    if (s.metric == VoronoiMetric::Euclidean) {
        const Vec3f d = a - b;
        return d.x * d.x + d.y * d.y + d.z * d.z;
    }
    if (s.metric == VoronoiMetric::Minkowski) {
        const Vec3f d = vabs(a - b);
        return std::pow(d.x, s.exponent) + std::pow(d.y, s.exponent) + std::pow(d.z, s.exponent);
    }
    return voronoi_distance(a, b, s);
}

struct VoronoiOctave {
    float distance = 0.0f;
    Vec3f color{0.0f};
};

// Coordinates Tandem evaluates (cells within an int; Cycles' own conversion would overflow).
constexpr float kVoronoiReach = 1.0e9f;

// One octave at `coord`: F1 by Cycles' bound ordering over the 27 nearest cells, F2 by
// the distances themselves, as Cycles orders each.
inline VoronoiOctave voronoi_octave(const Vec3f& coord, const VoronoiSettings& s) {
    VoronoiOctave out;
    if (!all_finite(coord) || std::fabs(coord.x) >= kVoronoiReach || std::fabs(coord.y) >= kVoronoiReach ||
        std::fabs(coord.z) >= kVoronoiReach) {
        return out;
    }
    const Vec3f cell_f{std::floor(coord.x), std::floor(coord.y), std::floor(coord.z)};
    const Vec3f local = coord - cell_f;
    const auto cx = static_cast<std::int32_t>(cell_f.x), cy = static_cast<std::int32_t>(cell_f.y),
               cz = static_cast<std::int32_t>(cell_f.z);
    const bool f2 = s.feature == VoronoiFeature::F2;
    constexpr float kFar = std::numeric_limits<float>::max();
    float best1 = kFar, best2 = kFar;
    Vec3f point1{0.0f}, point2{0.0f};
    std::int32_t cell1[3] = {0, 0, 0}, cell2[3] = {0, 0, 0};
    for (int k = -1; k <= 1; ++k) {
        for (int j = -1; j <= 1; ++j) {
            for (int i = -1; i <= 1; ++i) {
                const Vec3f offset{static_cast<float>(i), static_cast<float>(j), static_cast<float>(k)};
                const Vec3f point = offset + hash_cell(cx + i, cy + j, cz + k) * s.randomness;
                const float d = f2 ? voronoi_distance(point, local, s) : voronoi_order(point, local, s);
                if (d < best1) {
                    best2 = best1;
                    point2 = point1;
                    std::copy(std::begin(cell1), std::end(cell1), std::begin(cell2));
                    best1 = d;
                    point1 = point;
                    cell1[0] = cx + i;
                    cell1[1] = cy + j;
                    cell1[2] = cz + k;
                } else if (d < best2) {
                    best2 = d;
                    point2 = point;
                    cell2[0] = cx + i;
                    cell2[1] = cy + j;
                    cell2[2] = cz + k;
                }
            }
        }
    }
    if (f2) {
        out.distance = best2;
        out.color = hash_cell(cell2[0], cell2[1], cell2[2]);
    } else {
        out.distance = voronoi_distance(point1, local, s);
        out.color = hash_cell(cell1[0], cell1[1], cell1[2]);
    }
    return out;
}

// The largest distance an octave's feature can lie at normalized: Cycles' max_distance,
// the metric's length of (1/2 + randomness/2) on each axis, twice that for F2.
inline float voronoi_max_distance(const VoronoiSettings& s) {
    const float half = 0.5f + 0.5f * s.randomness;
    return voronoi_distance(Vec3f(0.0f), Vec3f(half), s) * (s.feature == VoronoiFeature::F2 ? 2.0f : 1.0f);
}

// The Voronoi Texture at `co` (before Scale): Distance, and Color, over its octaves.
inline VoronoiOctave voronoi_texture(const Vec3f& co, const VoronoiSettings& s) {
    const Vec3f coord = co * s.scale;
    float amplitude = 1.0f, max_amplitude = 0.0f, frequency = 1.0f;
    VoronoiOctave out;
    const bool single = s.detail == 0.0f || s.roughness == 0.0f;
    for (int i = 0; static_cast<float>(i) <= std::ceil(s.detail); ++i) {
        const VoronoiOctave octave = voronoi_octave(coord * frequency, s);
        if (single) {
            max_amplitude = 1.0f;
            out = octave;
            break;
        }
        if (static_cast<float>(i) <= s.detail) {
            max_amplitude += amplitude;
            out.distance += octave.distance * amplitude;
            out.color = out.color + octave.color * amplitude;
            frequency *= s.lacunarity;
            amplitude *= s.roughness;
        } else {
            const float remainder = s.detail - std::floor(s.detail);
            if (remainder != 0.0f) {
                max_amplitude = lerp(max_amplitude, max_amplitude + amplitude, remainder);
                out.distance = lerp(out.distance, out.distance + octave.distance * amplitude, remainder);
                const Vec3f more = out.color + octave.color * amplitude;
                out.color = {lerp(out.color.x, more.x, remainder), lerp(out.color.y, more.y, remainder),
                             lerp(out.color.z, more.z, remainder)};
            }
        }
    }
    if (s.normalize) {
        out.distance /= max_amplitude * voronoi_max_distance(s);
        out.color = out.color * (1.0f / max_amplitude);
    }
    // Past float (a Minkowski exponent near 0 or below): 0, within the bounds.
    if (!std::isfinite(out.distance)) out.distance = 0.0f;
    if (!all_finite(out.color)) out.color = Vec3f(0.0f);
    return out;
}

// Bounds on voronoi_texture's Distance (>= 0) and Color channels ([0, sum of amplitudes]),
// from the farthest a feature point of the 27 cells can be: 2 on each axis.
inline void voronoi_bounds(const VoronoiSettings& s, float& distance_high, float& color_high) {
    float total = 0.0f, amplitude = 1.0f, whole = 0.0f;
    const bool single = s.detail == 0.0f || s.roughness == 0.0f;
    for (int i = 0; i <= (single ? 0 : static_cast<int>(std::ceil(s.detail))); ++i) {
        total += amplitude;
        if (static_cast<float>(i) <= s.detail) whole += amplitude;
        amplitude *= s.roughness;
    }
    const float farthest = voronoi_distance(Vec3f(0.0f), Vec3f(2.0f), s);
    distance_high = farthest * total;
    // Every metric grows with each |component| (each at most 2), so (2, 2, 2) is the
    // farthest; a margin covers pow's roundings.
    distance_high *= 1.0f + 1e-4f;
    color_high = total;
    if (s.normalize) {
        const float least = std::max(whole, 1.0f);  // max_amplitude is at least the whole octaves'
        distance_high /= least * voronoi_max_distance(s);
        color_high /= least;
    }
    if (!std::isfinite(distance_high)) distance_high = std::numeric_limits<float>::max();
}

// The Wave Texture (Cycles' svm_wave): bands along an axis or the diagonal, or rings about
// an axis or a point, 20 radians per unit, shifted by Phase and by fBm noise (lacunarity 2,
// normalized) times Distortion, through a sine, saw or triangle profile.
enum class WaveType : std::uint8_t { Bands, Rings };
enum class WaveDirection : std::uint8_t { X, Y, Z, Other };  // Other: Diagonal bands, Spherical rings
enum class WaveProfile : std::uint8_t { Sine, Saw, Triangle };

struct WaveSettings {
    WaveType type = WaveType::Bands;
    WaveDirection direction = WaveDirection::X;
    WaveProfile profile = WaveProfile::Sine;
    float scale = 5.0f;
    float distortion = 0.0f;
    float detail = 2.0f;  // clamped to [0, 15]
    float detail_scale = 1.0f;
    float detail_roughness = 0.5f;
    float phase = 0.0f;
};

inline float wave_texture(const Vec3f& co, const WaveSettings& s) {
    constexpr float kTwoPi = 6.28318530717958647692f;
    Vec3f p = co * s.scale;
    p = (p + Vec3f(0.000001f)) * 0.999999f;  // off unit coordinates, as Cycles
    float n = 0.0f;
    if (s.type == WaveType::Bands) {
        switch (s.direction) {
            case WaveDirection::X: n = p.x * 20.0f; break;
            case WaveDirection::Y: n = p.y * 20.0f; break;
            case WaveDirection::Z: n = p.z * 20.0f; break;
            case WaveDirection::Other: n = (p.x + p.y + p.z) * 10.0f; break;
        }
    } else {
        Vec3f r = p;
        if (s.direction == WaveDirection::X) r.x = 0.0f;
        if (s.direction == WaveDirection::Y) r.y = 0.0f;
        if (s.direction == WaveDirection::Z) r.z = 0.0f;
        n = length(r) * 20.0f;
    }
    n += s.phase;
    if (s.distortion != 0.0f) {
        NoiseSettings noise;
        noise.detail = s.detail;
        noise.roughness = s.detail_roughness;
        noise.lacunarity = 2.0f;
        noise.normalize = true;
        n += s.distortion * (fbm(p * s.detail_scale, noise) * 2.0f - 1.0f);
    }
    float f = 0.0f;
    if (s.profile == WaveProfile::Sine) {
        f = 0.5f + 0.5f * std::sin(n - 0.5f * 3.14159265358979323846f);
    } else {
        const float t = n / kTwoPi;
        f = s.profile == WaveProfile::Saw ? t - std::floor(t) : std::fabs(t - std::floor(t + 0.5f)) * 2.0f;
    }
    return std::isfinite(f) ? f : 0.0f;
}

// The Brick Texture (Cycles' svm_brick and svm_node_tex_brick): rows of bricks, every
// offset_frequency-th row shifted by Offset and every squash_frequency-th squashed, each
// brick tinted between the two colours by an integer hash of its row and number, mortar
// at their edges; Fac is the mortar's share.
struct BrickSettings {
    Vec3f color1{0.8f, 0.8f, 0.8f}, color2{0.2f, 0.2f, 0.2f}, mortar{0.0f, 0.0f, 0.0f};
    float scale = 5.0f;
    float mortar_size = 0.02f;
    float mortar_smooth = 0.1f;
    float bias = 0.0f;
    float brick_width = 0.5f;
    float row_height = 0.25f;
    float offset = 0.5f;
    std::int32_t offset_frequency = 2;
    float squash = 1.0f;
    std::int32_t squash_frequency = 2;
};

// Cycles' brick_noise: a fast integer hash to [0, 1).
inline float brick_noise(std::uint32_t n) {
    n = (n + 1013u) & 0x7fffffffu;
    n = (n >> 13) ^ n;
    const std::uint32_t nn = (n * (n * n * 60493u + 19990303u) + 1376312589u) & 0x7fffffffu;
    return 0.5f * (static_cast<float>(nn) / 1073741824.0f);
}

// floor(x) as an int, 0 where that is past an int (or x not finite): Cycles' floor_to_int
// without its overflow.
inline std::int32_t floor_cell(float x) {
    const float f = std::floor(x);
    return f > -2147483520.0f && f < 2147483520.0f ? static_cast<std::int32_t>(f) : 0;
}

// The colour (Color) or mortar share (Fac) at `co` (before Scale).
inline Vec3f brick_texture(const Vec3f& co, const BrickSettings& s, bool fac) {
    const Vec3f p = co * s.scale;
    float width = s.brick_width, offset = 0.0f;
    const std::int32_t row = floor_cell(p.y / s.row_height);
    if (s.offset_frequency != 0 && s.squash_frequency != 0) {
        width *= (row % s.squash_frequency) ? 1.0f : s.squash;
        offset = (row % s.offset_frequency) ? 0.0f : width * s.offset;
    }
    const std::int32_t brick = floor_cell((p.x + offset) / width);
    const float x = (p.x + offset) - width * static_cast<float>(brick);
    const float y = p.y - s.row_height * static_cast<float>(row);
    const float hashed = brick_noise((static_cast<std::uint32_t>(row) << 16) +
                                     (static_cast<std::uint32_t>(brick) & 0xFFFFu)) + s.bias;
    const float tint = hashed >= 0.0f ? std::min(hashed, 1.0f) : 0.0f;
    float edge = std::min(std::min(x, y), std::min(width - x, s.row_height - y));
    float mortar = 0.0f;
    if (!(edge >= s.mortar_size)) {  // a NaN edge (zero sizes) counts as mortar
        if (s.mortar_smooth == 0.0f) {
            mortar = 1.0f;
        } else {
            edge = 1.0f - edge / s.mortar_size;
            const float t = edge / s.mortar_smooth;
            mortar = t <= 0.0f ? 0.0f : t >= 1.0f ? 1.0f : 3.0f * t * t - 2.0f * t * t * t;
            if (!std::isfinite(mortar)) mortar = 1.0f;
        }
    }
    if (fac) return Vec3f(mortar);
    Vec3f colour = s.color1;
    if (mortar != 1.0f) colour = s.color1 * (1.0f - tint) + s.color2 * tint;
    return colour * (1.0f - mortar) + s.mortar * mortar;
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
