// Deterministic sample points: Owen-scrambled Sobol points with shuffled indices
// (Burley 2020, "Practical Hash-based Owen Scrambling", the sampler of Cycles' default
// Sobol-Burley pattern). Sample n of a stream is a pure function of (seed, pixel, stream,
// n): the image is the same for any tile size, thread count or tracing strategy. A stream
// is one 2D decision of a path (the pixel jitter, a light sample, the AO directions at one
// vertex, a GI bounce), keyed by the path's identity. Within a stream the first 2^k
// samples form a (0, 2)-net (stratified in every elementary box); across streams the
// index shuffle makes the dimensions independent.
//
// Even and odd pixel samples draw from two independently scrambled sequences (two
// replicas of randomised QMC): the image's error estimate compares the even- and
// odd-sample means (tile_renderer.cpp), which is only right if they are independent
// estimates. Interleaving one net instead made each half far less stratified than the
// whole and the estimate 6x too high.
//
// An earlier version gave every stream the same R2 lattice, only rotated: the pixel jitter
// and the light sample of one pixel then moved in lock-step, so a pixel converged to the
// integral over a 2D slice of its 4D domain, a seed-dependent error that more samples
// never removed (measured: relative RMSE stuck at 1.6 % from 128 spp on, tools/cycles_compare.py).
#pragma once

#include <cstdint>

namespace tandem {

// PCG-style integer hash (Jarzynski & Olano 2020, "Hash Functions for GPU Rendering").
constexpr std::uint32_t hash_u32(std::uint32_t x) {
    const std::uint32_t state = x * 747796405u + 2891336453u;
    const std::uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Maps 24 random bits to [0, 1); never returns 1. (Through a signed int, the same value:
// SSE converts only signed integers to floats, and the compiler left loops of unsigned
// conversions scalar.)
constexpr float u32_to_unit(std::uint32_t bits) {
    return static_cast<float>(static_cast<std::int32_t>(bits >> 8)) * (1.0f / 16777216.0f);
}

// Streams of a path vertex, mixed into its key (see path_child_key).
enum class SampleUse : std::uint32_t {
    PixelJitter = 0,
    AmbientOcclusion = 1,
    DiffuseBounce = 2,
    LightSample = 3,
    MicrofacetNormal = 4,  // the GGX normal a rough reflection or refraction is sampled about
};

constexpr std::uint32_t stream_key(std::uint32_t path_key, SampleUse use) {
    const auto u = static_cast<std::uint32_t>(use);
    // The first four uses keep the keys they had when they were the only ones, so the
    // images of scenes that use only them stay the same; later uses (which would collide
    // with the next key's uses under path_key * 4 + u) are hashed apart from them.
    constexpr std::uint32_t kFirstUses = 4;
    if (u < kFirstUses) return hash_u32(path_key * kFirstUses + u);
    return hash_u32(hash_u32(path_key * kFirstUses) ^ hash_u32(0x9e3779b9u * u));
}

// The stream of light `light` at a path vertex: one per light, so lights sample independently.
constexpr std::uint32_t light_stream_key(std::uint32_t path_key, std::uint32_t light) {
    return hash_u32(stream_key(path_key, SampleUse::LightSample) + hash_u32(light));
}

// The key of a path's child: 0 is the camera path; kind distinguishes the children of one vertex.
constexpr std::uint32_t path_child_key(std::uint32_t path_key, std::uint32_t kind) {
    return hash_u32(path_key * 8u + kind + 1u);
}

constexpr std::uint32_t reverse_bits(std::uint32_t x) {
    x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
    x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
    x = ((x >> 4) & 0x0f0f0f0fu) | ((x & 0x0f0f0f0fu) << 4);
    x = ((x >> 8) & 0x00ff00ffu) | ((x & 0x00ff00ffu) << 8);
    return (x >> 16) | (x << 16);
}

// Laine & Karras' permutation with Burley's constants, on a bit-reversed fraction: each
// bit flipped by a hash of the bits below it (in the fraction, the bits above it).
constexpr std::uint32_t laine_karras_permutation(std::uint32_t x, std::uint32_t seed) {
    x += seed;
    x ^= x * 0x6c50b47cu;
    x ^= x * 0xb82f1e52u;
    x ^= x * 0xc7afe638u;
    x ^= x * 0x8d22f6e6u;
    return x;
}

// Owen scrambling of a 32-bit fraction.
constexpr std::uint32_t owen_scramble(std::uint32_t x, std::uint32_t seed) {
    return reverse_bits(laine_karras_permutation(reverse_bits(x), seed));
}

// The first two Sobol dimensions as 32-bit fractions: van der Corput, and the second
// dimension, whose direction numbers are v_k = v_{k-1} ^ (v_{k-1} >> 1) from v_0 = 2^31.
constexpr std::uint32_t sobol_dimension0(std::uint32_t index) { return reverse_bits(index); }

namespace detail {
// The second dimension by its definition: one xor of a direction number per set index bit
// (32 steps for a scrambled index). Kept as the reference the fast form is checked against.
constexpr std::uint32_t sobol_dimension1_by_directions(std::uint32_t index) {
    std::uint32_t result = 0, direction = 1u << 31;
    for (; index; index >>= 1, direction ^= direction >> 1) {
        if (index & 1u) result ^= direction;
    }
    return result;
}
}  // namespace detail

// The same in five steps, bit-reversed: v_k = (1 + S)^k v_0 with S a right shift, and
// (1 + S)^k has S^i exactly where C(k, i) is odd, i.e. where i's bits are a subset of k's
// (Lucas). So bit 31 - i of the result is the parity of the index bits k with i a subset
// of k: a superset-sum transform over the bit positions, one step per bit of a position
// (5 for 32 bits). The AO and light samplers draw it for every ray.
constexpr std::uint32_t sobol_dimension1_reversed(std::uint32_t index) {
    index ^= (index & 0xAAAAAAAAu) >> 1;   // positions with bit 0 set fold into those without
    index ^= (index & 0xCCCCCCCCu) >> 2;   // bit 1
    index ^= (index & 0xF0F0F0F0u) >> 4;   // bit 2
    index ^= (index & 0xFF00FF00u) >> 8;   // bit 3
    index ^= (index & 0xFFFF0000u) >> 16;  // bit 4
    return index;
}
constexpr std::uint32_t sobol_dimension1(std::uint32_t index) { return reverse_bits(sobol_dimension1_reversed(index)); }
static_assert(sobol_dimension1(1u) == detail::sobol_dimension1_by_directions(1u));
static_assert(sobol_dimension1(0xffffffffu) == detail::sobol_dimension1_by_directions(0xffffffffu));
static_assert(sobol_dimension1(0x9e3779b9u) == detail::sobol_dimension1_by_directions(0x9e3779b9u));
static_assert(sobol_dimension1(0x12345678u) == detail::sobol_dimension1_by_directions(0x12345678u));
static_assert(sobol_dimension1(hash_u32(7u)) == detail::sobol_dimension1_by_directions(hash_u32(7u)));

// The shortcut SampleStream::sample takes, checked against the composition it stands for.
static_assert(reverse_bits(laine_karras_permutation(0x2545f491u, 0x9e3779b9u)) ==
              owen_scramble(sobol_dimension0(0x2545f491u), 0x9e3779b9u));
static_assert(reverse_bits(laine_karras_permutation(sobol_dimension1_reversed(0x2545f491u), 0x7f4a7c15u)) ==
              owen_scramble(sobol_dimension1(0x2545f491u), 0x7f4a7c15u));

struct SampleStream {
    struct Scramble {
        std::uint32_t shuffle, x, y;
    };
    Scramble replicas[2];  // for even and for odd pixel samples

    SampleStream(std::uint32_t seed, std::uint32_t pixel_index, std::uint32_t stream) {
        std::uint32_t h = hash_u32(pixel_index ^ hash_u32(seed ^ hash_u32(stream)));
        for (Scramble& r : replicas) {
            r = {h, hash_u32(h ^ 0x9e3779b9u), hash_u32(h ^ 0x7f4a7c15u)};
            h = hash_u32(h ^ 0x85ebca6bu);
        }
    }

    // Point `sub` of `subs` (e.g. AO ray j of n) of pixel sample `pixel_sample`, in [0, 1)^2.
    void sample(std::uint32_t pixel_sample, std::uint32_t sub, std::uint32_t subs, float& sx, float& sy) const {
        point(replica(pixel_sample), point_index(pixel_sample, sub, subs), sx, sy);
    }
    void sample(std::uint32_t pixel_sample, float& sx, float& sy) const { sample(pixel_sample, 0, 1, sx, sy); }

    // Where sample(pixel_sample, sub, subs) draws from: a replica, and a point index in it.
    const Scramble& replica(std::uint32_t pixel_sample) const { return replicas[pixel_sample & 1u]; }
    static constexpr std::uint32_t point_index(std::uint32_t pixel_sample, std::uint32_t sub, std::uint32_t subs) {
        return (pixel_sample >> 1) * subs + sub;
    }

    // Point `index` of replica `r`: owen_scramble(sobol_dimension0(index'), r.x) and
    // owen_scramble(sobol_dimension1(index'), r.y) of the shuffled index', without the bit
    // reversals that cancel (reverse_bits is its own inverse). Branch-free integer code,
    // always inlined, and u32_to_unit converts a signed integer: so a loop of points over
    // many streams (the ISA kernels' sample_points, scene/trace_kernels.cpp) vectorizes.
    [[gnu::always_inline]] static void point(const Scramble& r, std::uint32_t index, float& sx, float& sy) {
        const std::uint32_t shuffled = owen_scramble(index, r.shuffle);
        sx = u32_to_unit(reverse_bits(laine_karras_permutation(shuffled, r.x)));
        sy = u32_to_unit(reverse_bits(laine_karras_permutation(sobol_dimension1_reversed(shuffled), r.y)));
    }
};

}  // namespace tandem
