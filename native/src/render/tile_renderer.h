// Renders an image in tiles on native worker threads and hands finished tiles to the
// caller as they complete, so the Blender engine can stream them into its result.
#pragma once

#include <atomic>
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
#include "integrator.h"
#include "render_plan.h"
#include "settings.h"
#include "shading.h"

namespace tandem {

struct RenderedTile {
    TileRect rect;
    std::vector<float> rgba;  // rect.w * rect.h pixels, rows bottom-up
};

// Sums behind the image's estimated error (see RenderJob::finish_tile).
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

struct RenderStats {
    RayCounts rays;
    NoiseSums noise;  // over the finished tiles
    double build_seconds = 0.0;   // the tree of the camera rays, built before the workers start
    double render_seconds = 0.0;  // tracing and shading, after that build (lazy builds included)
    std::uint32_t tiles_done = 0;
    std::uint32_t tiles_total = 0;
    unsigned threads = 0;
    bool cancelled = false;
    bool finished = false;
    std::string error;  // set if the render stopped on an exception
};

class RenderJob {
public:
    RenderJob(std::shared_ptr<const Scene> scene, ShadingInputs shading, Camera camera, RenderSettings settings);
    ~RenderJob();
    RenderJob(const RenderJob&) = delete;
    RenderJob& operator=(const RenderJob&) = delete;

    // Starts the build and the workers in the background and returns at once.
    void start();
    // Waits up to `timeout_seconds` for tiles and returns those finished since the last call.
    std::vector<RenderedTile> wait_tiles(double timeout_seconds);
    // Asks the workers to stop; they finish the sample pass they are in (well under 100 ms).
    void cancel();
    // Blocks until all workers have stopped.
    void join();
    RenderStats stats() const;
    const RenderPlan& plan() const { return plan_; }
    const RenderSettings& settings() const { return settings_; }
    const Scene& scene() const { return *scene_; }

private:
    void run();
    void work(unsigned worker);
    void guarded_work(unsigned worker);
    static NoiseSums finish_tile(std::vector<float>& even, const std::vector<float>& odd, std::uint32_t samples);
    void record_error(const char* what);

    std::shared_ptr<const Scene> scene_;
    ShadingInputs shading_;
    Camera camera_;
    RenderSettings settings_;
    RenderPlan plan_;
    std::vector<TileRect> tiles_;

    bool started_ = false;
    std::atomic<bool> cancel_{false};
    std::atomic<std::uint32_t> next_tile_{0};
    std::thread coordinator_;

    mutable std::mutex mutex_;
    std::condition_variable tile_ready_;
    std::vector<RenderedTile> finished_tiles_;
    RenderStats stats_;
};

}  // namespace tandem
