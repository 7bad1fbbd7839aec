// Renders an image progressively, in passes of samples over all tiles, on native worker
// threads. After each pass the image's error is estimated without a reference (from the
// even- and odd-sample halves) and the stopping rules are checked; tiles are handed to
// the caller as each pass finishes them, so the Blender engine streams a refining image.
#pragma once

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "../scene/scene.h"
#include "camera.h"
#include "emitters.h"
#include "integrator.h"
#include "render_plan.h"
#include "settings.h"
#include "shading.h"

namespace tandem {

struct RenderedTile {
    TileRect rect;            // in the whole image's pixels
    std::vector<float> rgba;  // rect.w * rect.h pixels, rows bottom-up: the mean so far
    std::uint32_t samples = 0;
    // The passes that are on, per pixel like rgba: depth (1 value), normal (3), AO (1, grey).
    std::vector<float> depth, normal, ao;
};

// Sums behind the image's estimated error (see estimate_noise).
struct NoiseSums {
    double squared_error = 0.0;
    double squared_value = 0.0;
    std::uint64_t values = 0;

    NoiseSums& operator+=(const NoiseSums& o) {
        squared_error += o.squared_error;
        squared_value += o.squared_value;
        values += o.values;
        return *this;
    }
    // Relative RMS error of the image estimate; negative when it cannot be estimated (1 spp).
    double relative_rmse() const {
        return values && squared_value > 0.0 ? std::sqrt(squared_error / squared_value) : -1.0;
    }
};

// One point of the error-against-time trace: the state after a finished pass.
struct PassRecord {
    std::uint32_t samples = 0;   // per pixel, after this pass
    double seconds = 0.0;        // since rendering started (after the camera tree's build)
    double estimated_error = -1.0;  // relative RMS; negative with 1 sample
    std::uint64_t rays = 0;      // all rays traced so far
};

enum class StopReason : std::uint8_t { Running, Samples, TimeLimit, NoiseThreshold, Cancelled, Error };
const char* stop_reason_name(StopReason reason);

struct RenderStats {
    RayCounts rays;
    double build_seconds = 0.0;   // the tree of the camera rays, built before the workers start
    double render_seconds = 0.0;  // tracing and shading, after that build (lazy builds included)
    std::uint32_t tiles_done = 0;  // tiles that finished the latest pass
    std::uint32_t tiles_total = 0;
    std::uint32_t samples_done = 0;  // per pixel, in every tile
    double progress = 0.0;           // fraction of the sample budget done
    std::vector<PassRecord> passes;
    unsigned threads = 0;
    std::uint64_t emitter_triangles = 0;  // emissive triangles sampled as lights (emitters.h)
    StopReason stop_reason = StopReason::Running;
    bool cancelled = false;
    bool finished = false;
    std::string error;  // set if the render stopped on an exception

    double estimated_error() const { return passes.empty() ? -1.0 : passes.back().estimated_error; }
};

class RenderJob {
public:
    RenderJob(std::shared_ptr<const Scene> scene, ShadingInputs shading, Camera camera, RenderSettings settings);
    ~RenderJob();
    RenderJob(const RenderJob&) = delete;
    RenderJob& operator=(const RenderJob&) = delete;

    // Starts the build and the workers in the background and returns at once.
    void start();
    // Waits up to `timeout_seconds` for tiles and returns those updated since the last call.
    std::vector<RenderedTile> wait_tiles(double timeout_seconds);
    // Asks the workers to stop; they finish the sample they are in (well under 100 ms).
    void cancel();
    // Blocks until all workers have stopped.
    void join();
    RenderStats stats() const;
    const RenderPlan& plan() const { return plan_; }
    const RenderSettings& settings() const { return settings_; }
    const Scene& scene() const { return *scene_; }

private:
    // A tile's running sums: even- and odd-numbered samples apart, for the error estimate.
    struct TileState {
        TileRect rect;
        std::vector<float> even, odd;  // RGBA sums, rows bottom-up
        PassSums passes;
        std::uint32_t samples = 0;
    };
    using Clock = std::chrono::steady_clock;

    void run();
    void run_pass(std::uint32_t first_sample, std::uint32_t end_sample);
    void work(std::uint32_t first_sample, std::uint32_t end_sample);
    void guarded_work(std::uint32_t first_sample, std::uint32_t end_sample);
    bool out_of_time() const;
    NoiseSums estimate_noise() const;
    static std::vector<float> tile_mean(const TileState& tile);
    static RenderedTile tile_update(const TileState& tile);
    void record_error(const char* what);

    std::shared_ptr<const Scene> scene_;
    ShadingInputs shading_;
    Camera camera_;
    RenderSettings settings_;
    RenderPlan plan_;
    EmitterTable emitters_;  // filled before the workers start, when the plan samples emitters
    std::vector<TileState> tiles_;
    Clock::time_point render_start_;

    bool started_ = false;
    std::atomic<bool> cancel_{false};
    std::atomic<bool> stop_pass_{false};  // cancel or time limit: workers end the pass early
    std::atomic<std::uint32_t> next_tile_{0};
    std::thread coordinator_;

    mutable std::mutex mutex_;
    std::condition_variable tile_ready_;
    std::vector<RenderedTile> finished_tiles_;
    RenderStats stats_;
};

}  // namespace tandem
