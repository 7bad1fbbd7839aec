// Deterministic sample points. Each (pixel, stream) pair gets a hashed Cranley-Patterson
// rotation of the R2 low-discrepancy sequence (Roberts 2018), so sample n of a stream is a
// pure function of (seed, pixel, stream, n): the image is the same for any tile size,
// thread count or tracing strategy. A stream is one 2D decision of a path (the pixel
// jitter, the AO directions at one vertex, a GI bounce), keyed by the path's identity,
// so the points along one stream stay stratified across the samples of a pixel.
#pragma once

#include <cstdint>

namespace tandem {

// PCG-style integer hash (Jarzynski & Olano 2020, "Hash Functions for GPU Rendering").
constexpr std::uint32_t hash_u32(std::uint32_t x) {
    const std::uint32_t state = x * 747796405u + 2891336453u;
    const std::uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Maps 24 random bits to [0, 1); never returns 1.
constexpr float u32_to_unit(std::uint32_t bits) { return static_cast<float>(bits >> 8) * (1.0f / 16777216.0f); }

// Streams of a path vertex, mixed into its key (see path_child_key).
enum class SampleUse : std::uint32_t { PixelJitter = 0, AmbientOcclusion = 1, DiffuseBounce = 2, LightSample = 3 };

constexpr std::uint32_t stream_key(std::uint32_t path_key, SampleUse use) {
    return hash_u32(path_key * 4u + static_cast<std::uint32_t>(use));
}

// The stream of light `light` at a path vertex: one per light, so lights sample independently.
constexpr std::uint32_t light_stream_key(std::uint32_t path_key, std::uint32_t light) {
    return hash_u32(stream_key(path_key, SampleUse::LightSample) + hash_u32(light));
}

// The key of a path's child: 0 is the camera path; kind distinguishes the children of one vertex.
constexpr std::uint32_t path_child_key(std::uint32_t path_key, std::uint32_t kind) {
    return hash_u32(path_key * 8u + kind + 1u);
}

struct SampleStream {
    float rotation_x, rotation_y;

    SampleStream(std::uint32_t seed, std::uint32_t pixel_index, std::uint32_t stream) {
        const std::uint32_t h = hash_u32(pixel_index ^ hash_u32(seed ^ hash_u32(stream)));
        rotation_x = u32_to_unit(h);
        rotation_y = u32_to_unit(hash_u32(h));
    }

    // Sample n in [0, 1)^2.
    void sample(std::uint32_t n, float& sx, float& sy) const {
        // 1/g and 1/g^2 for the plastic number g: the generalised golden ratio in 2D.
        constexpr double kA1 = 0.7548776662466927;
        constexpr double kA2 = 0.5698402909980532;
        const double fx = rotation_x + kA1 * n;
        const double fy = rotation_y + kA2 * n;
        sx = static_cast<float>(fx - static_cast<double>(static_cast<std::uint64_t>(fx)));
        sy = static_cast<float>(fy - static_cast<double>(static_cast<std::uint64_t>(fy)));
        // Guard the float rounding of values just below 1.
        if (sx >= 1.0f) sx = 0.0f;
        if (sy >= 1.0f) sy = 0.0f;
    }
};

}  // namespace tandem
