#include "tile_renderer.h"

#include <algorithm>
#include <system_error>

#include "../accel/bvh_build.h"
#include "../core/parallel.h"
#include "ggx_albedo.h"

namespace tandem {
namespace {

// The first pass takes 2 samples, so the first update already has an error estimate;
// each later pass doubles the samples so far, so updates come at evenly spaced points
// of a log-log error-against-time plot and the passes' overhead stays logarithmic.
constexpr std::uint32_t kFirstPassSamples = 2;

std::uint32_t next_pass_end(std::uint32_t done, std::uint32_t budget) {
    const std::uint32_t step = done == 0 ? kFirstPassSamples : done;
    return std::min(budget, done + step);
}

}  // namespace

const char* stop_reason_name(StopReason reason) {
    switch (reason) {
        case StopReason::Running: return "running";
        case StopReason::Samples: return "samples";
        case StopReason::TimeLimit: return "time limit";
        case StopReason::NoiseThreshold: return "noise threshold";
        case StopReason::Cancelled: return "cancelled";
        case StopReason::Error: return "error";
    }
    return "?";
}

namespace {

// The shading inputs with every material's derived values set (Material::prepare).
ShadingInputs prepared(ShadingInputs shading) {
    shading.prepare();
    return shading;
}

}  // namespace

RenderJob::RenderJob(std::shared_ptr<const Scene> scene, ShadingInputs shading, Camera camera,
                     RenderSettings settings)
    : scene_(std::move(scene)),
      shading_(prepared(std::move(shading))),
      camera_(camera),
      settings_(settings),
      plan_(plan_render(shading_, settings_)) {
    // Tiles cover the region to trace (the whole image unless it is a border render).
    if (settings_.region_w == 0 || settings_.region_h == 0) {
        settings_.region_x = settings_.region_y = 0;
        settings_.region_w = settings_.width;
        settings_.region_h = settings_.height;
    }
    const std::uint32_t ts = std::max<std::uint32_t>(settings_.tile_size, 1);
    const std::uint32_t x_end = settings_.region_x + settings_.region_w;
    const std::uint32_t y_end = settings_.region_y + settings_.region_h;
    for (std::uint32_t y = settings_.region_y; y < y_end; y += ts) {
        for (std::uint32_t x = settings_.region_x; x < x_end; x += ts) {
            TileState tile;
            tile.rect = {x, y, std::min(ts, x_end - x), std::min(ts, y_end - y)};
            tiles_.push_back(std::move(tile));
        }
    }
    settings_.samples = std::max<std::uint32_t>(settings_.samples, 1);
    stats_.tiles_total = static_cast<std::uint32_t>(tiles_.size());
    stats_.threads = settings_.threads ? settings_.threads : hardware_threads();
}

RenderJob::~RenderJob() {
    cancel();
    join();
}

void RenderJob::start() {
    if (started_) return;  // a job renders once
    started_ = true;
    coordinator_ = std::thread([this] { run(); });
}

void RenderJob::record_error(const char* what) {
    {
        const std::lock_guard<std::mutex> lock(mutex_);
        if (stats_.error.empty()) stats_.error = what;
    }
    cancel_.store(true);
    stop_pass_.store(true);
}

bool RenderJob::out_of_time() const {
    return settings_.time_limit > 0.0 &&
           std::chrono::duration<double>(Clock::now() - render_start_).count() >= settings_.time_limit;
}

void RenderJob::run() {
    const auto t0 = Clock::now();
    try {
        // The camera rays' tree, timed apart from rendering; Esc stops it too. Other trees
        // are built by the first batch routed to them.
        if (plan_.primary_tree == TreeKind::Bvh) {
            scene_->bvh(&cancel_);
        } else {
            scene_->kd_tree(&cancel_);
        }
        // Multiscatter GGX's albedo tables and the specular layer's, filled once per process
        // before the workers need them (so they never wait on each other for them); counted
        // in the build time.
        if (plan_.metal_albedo_table) GgxAlbedoTable::get();
        if (plan_.glass_albedo_table) GgxGlassAlbedoTable::get();
        if (plan_.specular_layer_table) GgxSpecularLayerTable::get();
        if (plan_.emitter_sampling) emitters_ = EmitterTable(*scene_, shading_);
    } catch (const BuildCancelled&) {
        // cancel_ is already set: no pass starts
    } catch (const std::exception& e) {
        record_error(e.what());
    }
    render_start_ = Clock::now();
    {
        const std::lock_guard<std::mutex> lock(mutex_);
        stats_.build_seconds = std::chrono::duration<double>(render_start_ - t0).count();
        stats_.emitter_triangles = emitters_.size();
    }

    StopReason reason = StopReason::Samples;
    std::uint32_t done = 0;
    while (done < settings_.samples) {
        if (cancel_.load()) break;
        if (out_of_time()) {
            reason = StopReason::TimeLimit;
            break;
        }
        const std::uint32_t end = next_pass_end(done, settings_.samples);
        run_pass(done, end);
        const NoiseSums noise = estimate_noise();
        std::uint32_t complete = 0, least = end;
        for (const TileState& t : tiles_) {
            complete += t.samples == end;
            least = std::min(least, t.samples);
        }
        {
            const std::lock_guard<std::mutex> lock(mutex_);
            PassRecord pass;
            pass.samples = least;
            pass.seconds = std::chrono::duration<double>(Clock::now() - render_start_).count();
            pass.estimated_error = noise.relative_rmse();
            pass.rays = stats_.rays.total_rays();
            if (least > done) stats_.passes.push_back(pass);
            stats_.samples_done = least;
            stats_.tiles_done = complete;
        }
        tile_ready_.notify_all();
        if (least < end) {  // the pass was cut short
            if (!cancel_.load()) reason = StopReason::TimeLimit;
            break;
        }
        done = end;
        const double error = noise.relative_rmse();
        if (settings_.noise_threshold > 0.0 && error >= 0.0 && error <= settings_.noise_threshold &&
            done < settings_.samples) {
            reason = StopReason::NoiseThreshold;
            break;
        }
    }
    {
        const std::lock_guard<std::mutex> lock(mutex_);
        stats_.render_seconds = std::chrono::duration<double>(Clock::now() - render_start_).count();
        stats_.cancelled = cancel_.load() && stats_.error.empty();
        stats_.stop_reason = !stats_.error.empty() ? StopReason::Error
                             : stats_.cancelled    ? StopReason::Cancelled
                                                   : reason;
        stats_.finished = true;
    }
    tile_ready_.notify_all();
}

// Samples [first_sample, end_sample) of every tile, on all threads; returns when all
// workers have stopped.
void RenderJob::run_pass(std::uint32_t first_sample, std::uint32_t end_sample) {
    next_tile_.store(0);
    stop_pass_.store(cancel_.load());
    std::vector<std::thread> workers;
    for (unsigned w = 1; w < stats_.threads && w < tiles_.size() && !stop_pass_.load(); ++w) {
        try {
            workers.emplace_back([this, first_sample, end_sample] { guarded_work(first_sample, end_sample); });
        } catch (const std::system_error&) {
            break;  // fewer threads than asked for: the tile queue balances the rest
        }
    }
    guarded_work(first_sample, end_sample);
    for (auto& t : workers) t.join();
}

// Exceptions must not escape a std::thread (that would terminate Blender): they stop the
// render and are reported through stats().error.
void RenderJob::guarded_work(std::uint32_t first_sample, std::uint32_t end_sample) {
    try {
        work(first_sample, end_sample);
    } catch (const BuildCancelled&) {
        // a lazy tree build stopped by cancel(): cancel_ is set, the render ends cancelled
        stop_pass_.store(true);
    } catch (const std::exception& e) {
        record_error(e.what());
    } catch (...) {
        record_error("unknown native error");
    }
}

void RenderJob::work(std::uint32_t first_sample, std::uint32_t end_sample) {
    const Integrator integrator(*scene_, shading_, camera_, settings_, plan_, emitters_);
    RayDispatcher dispatcher(*scene_, settings_.strategy, plan_.wide_width, &cancel_);
    TileScratch scratch;
    while (!stop_pass_.load(std::memory_order_relaxed)) {
        const std::uint32_t index = next_tile_.fetch_add(1);
        if (index >= tiles_.size()) break;
        TileState& tile = tiles_[index];  // this worker's alone until the pass ends
        const std::size_t pixels = static_cast<std::size_t>(tile.rect.w) * tile.rect.h;
        tile.even.resize(4 * pixels, 0.0f);
        tile.odd.resize(4 * pixels, 0.0f);
        if (settings_.passes.depth) tile.passes.depth.resize(pixels, kBackgroundDepth);
        if (settings_.passes.normal) tile.passes.normal.resize(3 * pixels, 0.0f);
        if (settings_.passes.ao) tile.passes.ao.resize(pixels, 0.0f);
        RayCounts counts;
        const std::uint32_t before = tile.samples;
        for (std::uint32_t s = first_sample; s < end_sample; ++s) {
            if (cancel_.load(std::memory_order_relaxed)) {
                stop_pass_.store(true);
                break;
            }
            if (out_of_time()) {  // the time limit ends the pass mid-way; tiles keep their samples
                stop_pass_.store(true);
                break;
            }
            integrator.add_sample_pass(tile.rect, s, s % 2 == 0 ? tile.even : tile.odd, tile.passes, scratch,
                                       dispatcher, counts);
            tile.samples = s + 1;
        }
        RenderedTile update;
        if (tile.samples > before) update = tile_update(tile);
        {
            const std::lock_guard<std::mutex> lock(mutex_);
            stats_.rays += counts;
            stats_.progress += static_cast<double>(tile.samples - before) /
                               (static_cast<double>(settings_.samples) * static_cast<double>(tiles_.size()));
            if (update.samples) finished_tiles_.push_back(std::move(update));
        }
        tile_ready_.notify_all();
    }
}

std::vector<float> RenderJob::tile_mean(const TileState& tile) {
    std::vector<float> mean(tile.even.size());
    const auto n = static_cast<float>(std::max<std::uint32_t>(tile.samples, 1));
    for (std::size_t i = 0; i < mean.size(); ++i) mean[i] = (tile.even[i] + tile.odd[i]) / n;
    return mean;
}

// A tile's means so far: RGBA and the passes that are on (the depth is the first sample's).
RenderedTile RenderJob::tile_update(const TileState& tile) {
    RenderedTile update;
    update.rect = tile.rect;
    update.rgba = tile_mean(tile);
    update.samples = tile.samples;
    const auto n = static_cast<float>(std::max<std::uint32_t>(tile.samples, 1));
    update.depth = tile.passes.depth;
    update.normal.resize(tile.passes.normal.size());
    for (std::size_t i = 0; i < update.normal.size(); ++i) update.normal[i] = tile.passes.normal[i] / n;
    update.ao.resize(tile.passes.ao.size());
    for (std::size_t i = 0; i < update.ao.size(); ++i) update.ao[i] = tile.passes.ao[i] / n;
    return update;
}

// The image's error without a reference: per RGB value, the half difference of the even-
// and odd-sample means estimates the error of their average (both halves are independent
// estimates of the same pixel); squared and summed over the image, next to the squared
// values themselves. Called between passes, when no worker writes the tiles.
NoiseSums RenderJob::estimate_noise() const {
    NoiseSums noise;
    for (const TileState& tile : tiles_) {
        const std::uint32_t n_odd = tile.samples / 2;
        const std::uint32_t n_even = tile.samples - n_odd;
        if (n_odd == 0) continue;
        for (std::size_t i = 0; i < tile.even.size(); ++i) {
            if (i % 4 == 3) continue;  // alpha
            const double even = static_cast<double>(tile.even[i]) / n_even;
            const double odd = static_cast<double>(tile.odd[i]) / n_odd;
            const double mean = (tile.even[i] + tile.odd[i]) / static_cast<double>(tile.samples);
            const double half_diff = 0.5 * (even - odd);
            noise.squared_error += half_diff * half_diff;
            noise.squared_value += mean * mean;
            ++noise.values;
        }
    }
    return noise;
}

std::vector<RenderedTile> RenderJob::wait_tiles(double timeout_seconds) {
    std::unique_lock<std::mutex> lock(mutex_);
    tile_ready_.wait_for(lock, std::chrono::duration<double>(std::max(0.0, timeout_seconds)),
                         [this] { return !finished_tiles_.empty() || stats_.finished; });
    std::vector<RenderedTile> out;
    out.swap(finished_tiles_);
    return out;
}

void RenderJob::cancel() {
    cancel_.store(true);
    stop_pass_.store(true);
}

void RenderJob::join() {
    if (coordinator_.joinable()) coordinator_.join();
}

RenderStats RenderJob::stats() const {
    const std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
}

}  // namespace tandem
