#include "tile_renderer.h"

#include <algorithm>
#include <chrono>
#include <system_error>

#include "../accel/bvh_build.h"
#include "../core/parallel.h"

namespace tandem {

RenderJob::RenderJob(std::shared_ptr<const Scene> scene, ShadingInputs shading, Camera camera,
                     RenderSettings settings)
    : scene_(std::move(scene)),
      shading_(std::move(shading)),
      camera_(camera),
      settings_(settings),
      plan_(plan_render(shading_, settings_)) {
    const std::uint32_t ts = std::max<std::uint32_t>(settings_.tile_size, 1);
    for (std::uint32_t y = 0; y < settings_.height; y += ts) {
        for (std::uint32_t x = 0; x < settings_.width; x += ts) {
            tiles_.push_back({x, y, std::min(ts, settings_.width - x), std::min(ts, settings_.height - y)});
        }
    }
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
}

// Exceptions must not escape a std::thread (that would terminate Blender): they stop the
// render and are reported through stats().error.
void RenderJob::guarded_work(unsigned worker) {
    try {
        work(worker);
    } catch (const BuildCancelled&) {
        // a lazy tree build stopped by cancel(): cancel_ is set, the render ends cancelled
    } catch (const std::exception& e) {
        record_error(e.what());
    } catch (...) {
        record_error("unknown native error");
    }
}

void RenderJob::run() {
    using clock = std::chrono::steady_clock;
    const auto t0 = clock::now();
    try {
        // The camera rays' tree, timed apart from rendering; Esc stops it too. Other trees
        // are built by the first batch routed to them.
        if (plan_.primary_tree == TreeKind::Bvh) {
            scene_->bvh(&cancel_);
        } else {
            scene_->kd_tree(&cancel_);
        }
    } catch (const BuildCancelled&) {
        // cancel_ is already set: the workers below return at once
    } catch (const std::exception& e) {
        record_error(e.what());
    }
    const auto t1 = clock::now();
    {
        const std::lock_guard<std::mutex> lock(mutex_);
        stats_.build_seconds = std::chrono::duration<double>(t1 - t0).count();
    }
    std::vector<std::thread> workers;
    for (unsigned w = 1; w < stats_.threads && !cancel_.load(); ++w) {
        try {
            workers.emplace_back([this, w] { guarded_work(w); });
        } catch (const std::system_error&) {
            break;  // fewer threads than asked for: the tile queue balances the rest
        }
    }
    guarded_work(0);
    for (auto& t : workers) t.join();
    const auto t2 = clock::now();
    {
        const std::lock_guard<std::mutex> lock(mutex_);
        stats_.render_seconds = std::chrono::duration<double>(t2 - t1).count();
        stats_.cancelled = cancel_.load();
        stats_.finished = true;
    }
    tile_ready_.notify_all();
}

// Turns a tile's even- and odd-sample sums into the mean (in `even`) and returns the
// error sums of that mean: per RGB value, the half difference of the two half-sample
// means estimates the error of their average (both halves are independent estimates of
// the same pixel), squared and summed, next to the squared values themselves.
NoiseSums RenderJob::finish_tile(std::vector<float>& even, const std::vector<float>& odd, std::uint32_t samples) {
    NoiseSums noise;
    const std::uint32_t n_odd = samples / 2;
    const std::uint32_t n_even = samples - n_odd;
    for (std::size_t i = 0; i < even.size(); ++i) {
        const float mean = (even[i] + odd[i]) / static_cast<float>(samples);
        if (n_odd > 0 && i % 4 != 3) {
            const double half_diff = 0.5 * (static_cast<double>(even[i]) / n_even - static_cast<double>(odd[i]) / n_odd);
            noise.squared_error += half_diff * half_diff;
            noise.squared_value += static_cast<double>(mean) * mean;
            ++noise.values;
        }
        even[i] = mean;
    }
    return noise;
}

void RenderJob::work(unsigned /*worker*/) {
    const Integrator integrator(*scene_, shading_, camera_, settings_, plan_);
    RayDispatcher dispatcher(*scene_, settings_.strategy, &cancel_);
    TileScratch scratch;
    const std::uint32_t samples = std::max<std::uint32_t>(settings_.samples, 1);
    std::vector<float> odd;  // sum of the odd-numbered samples, for the error estimate
    while (!cancel_.load(std::memory_order_relaxed)) {
        const std::uint32_t index = next_tile_.fetch_add(1);
        if (index >= tiles_.size()) break;
        const TileRect& rect = tiles_[index];
        const std::size_t values = 4 * static_cast<std::size_t>(rect.w) * rect.h;
        RenderedTile tile{rect, std::vector<float>(values, 0.0f)};  // sum of the even-numbered samples, then the mean
        odd.assign(values, 0.0f);
        RayCounts counts;
        std::uint32_t done = 0;
        for (; done < samples; ++done) {
            if (cancel_.load(std::memory_order_relaxed)) break;
            integrator.add_sample_pass(rect, done, done % 2 == 0 ? tile.rgba : odd, scratch, dispatcher, counts);
        }
        const bool complete = done == samples;
        NoiseSums noise;
        if (complete) noise = finish_tile(tile.rgba, odd, samples);
        {
            const std::lock_guard<std::mutex> lock(mutex_);
            stats_.rays += counts;
            if (complete) {
                ++stats_.tiles_done;
                stats_.noise += noise;
                finished_tiles_.push_back(std::move(tile));
            }
        }
        tile_ready_.notify_all();
    }
}

std::vector<RenderedTile> RenderJob::wait_tiles(double timeout_seconds) {
    std::unique_lock<std::mutex> lock(mutex_);
    tile_ready_.wait_for(lock, std::chrono::duration<double>(std::max(0.0, timeout_seconds)),
                         [this] { return !finished_tiles_.empty() || stats_.finished; });
    std::vector<RenderedTile> out;
    out.swap(finished_tiles_);
    return out;
}

void RenderJob::cancel() { cancel_.store(true); }

void RenderJob::join() {
    if (coordinator_.joinable()) coordinator_.join();
}

RenderStats RenderJob::stats() const {
    const std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
}

}  // namespace tandem
