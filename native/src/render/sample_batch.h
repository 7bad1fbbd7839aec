// Sample points of many streams drawn together: set() records each sample's replica and
// point index, and draw() computes them all in one call of the ISA kernels' sample_points
// (scene/trace_kernels.h), 16 lanes wide with AVX-512. Drawn one at a time in the baseline
// SSE code, a point is a chain of about a hundred dependent integer operations that the CPU
// waits on; drawn together they fill the SIMD lanes. The same integer arithmetic, so the
// same points, bit for bit, on every ISA.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "../scene/trace_kernels.h"
#include "sampler.h"

namespace tandem {

class SampleBatch {
public:
    // `count` samples, each to be set() before draw().
    void resize(std::size_t count) {
        for (std::vector<std::uint32_t>* v : {&shuffle_, &scramble_x_, &scramble_y_, &index_}) v->resize(count);
        u1_.resize(count);
        u2_.resize(count);
    }
    std::size_t size() const { return index_.size(); }

    // Sample k: point `index` of replica r (SampleStream::replica, point_index).
    void set(std::size_t k, const SampleStream::Scramble& r, std::uint32_t index) {
        shuffle_[k] = r.shuffle;
        scramble_x_[k] = r.x;
        scramble_y_[k] = r.y;
        index_[k] = index;
    }

    void draw() {
        active_trace_kernels().sample_points(shuffle_.data(), scramble_x_.data(), scramble_y_.data(), index_.data(),
                                             size(), u1_.data(), u2_.data());
    }

    // Sample k's coordinates, after draw().
    const float* u1() const { return u1_.data(); }
    const float* u2() const { return u2_.data(); }

private:
    std::vector<std::uint32_t> shuffle_, scramble_x_, scramble_y_, index_;
    std::vector<float> u1_, u2_;
};

}  // namespace tandem
