// What a render is asked to do: image, sampling, and which ray types to trace how.
#pragma once

#include <cstdint>

#include "dispatch.h"

namespace tandem {

// Deepest chain of reflection/refraction rays: each level can double the rays of a
// glass path, so 8 levels already allow 256 paths per camera sample.
constexpr std::uint32_t kMaxSpecularDepth = 8;
// Most alpha surfaces a path passes through (Cycles' default Transparent Max Bounces): a
// stack of alpha planes would otherwise make a chain of waves as long as the stack; what
// lies behind the last one is lost (black, and covering the film), as in Cycles. A shadow
// ray crosses at most what its path has left.
constexpr std::uint32_t kMaxTransparentBounces = 8;
// Most diffuse bounces: past a few, GI adds little that the next sample would not.
constexpr std::uint32_t kMaxDiffuseBounces = 16;
// Most AO rays per shading point and sample.
constexpr std::uint32_t kMaxAoSamples = 256;

// The render passes besides Combined, as Cycles defines them; a pass that is off is not
// computed (no buffers, no rays).
struct PassSet {
    // Distance along the camera's view axis to the first surface a pixel's first sample
    // sees (kBackgroundDepth where it sees none).
    bool depth = false;
    // World-space shading normal of the first hit, on the side the camera sees, averaged
    // over the samples (zero where a sample sees no surface).
    bool normal = false;
    // Ambient occlusion of the first hit: the unoccluded fraction of cosine-weighted rays
    // of length ao_distance, averaged over the samples (1 where a sample sees no surface).
    bool ao = false;
    // Cycles' View Layer Alpha Threshold: the depth and normal passes come from the first
    // surface along the camera's line of sight whose alpha is at least this (0: the first
    // surface, whatever its alpha).
    float alpha_threshold = 0.5f;

    bool any() const { return depth || normal || ao; }
};

// Depth of a pixel whose first sample hits nothing: Cycles' value.
constexpr float kBackgroundDepth = 1e10f;
// AO rays per camera hit and sample for the AO pass, where the shading traces none there
// (AO samples 0, or a surface that is not diffuse).
constexpr std::uint32_t kAoPassRays = 2;

struct RenderSettings {
    std::uint32_t width = 0, height = 0;
    // The part of the image to trace (a border render): pixels [x, x + w) x [y, y + h),
    // rows bottom-up; w = 0 means the whole image. Pixels keep their place in the whole
    // image (camera, sample pattern), so the region matches the whole render there.
    std::uint32_t region_x = 0, region_y = 0, region_w = 0, region_h = 0;
    PassSet passes;
    // Stopping rules, as in Cycles: the render ends at `samples` per pixel, or when
    // `time_limit` seconds of rendering have passed (0 = none), or after a pass whose
    // estimated relative error is at most `noise_threshold` (0 = none).
    std::uint32_t samples = 1;
    double time_limit = 0.0;
    double noise_threshold = 0.0;
    std::uint32_t seed = 0;
    // 32x32 pixels: 1024 primary rays per wavefront (16 bundles of 8x8), small enough
    // that cancelling waits at most one tile pass.
    std::uint32_t tile_size = 32;
    unsigned threads = 0;  // 0 = all cores
    bool transparent_background = false;

    Strategy strategy = Strategy::Coupled;
    // Reflection/refraction levels; 1 is the paper's setting.
    std::uint32_t max_depth = 1;
    // Ambient occlusion: rays per shading point (0 = off) and their length in scene units.
    std::uint32_t ao_samples = 0;
    float ao_distance = 10.0f;
    // Diffuse global illumination bounces (0 = direct light only).
    std::uint32_t gi_bounces = 0;
};

}  // namespace tandem
