// The AO rays of many points, made in two passes: add() records each point (its origin,
// cosine frame and sample stream's replica), and make() draws the samples of all the
// points' rays together (SampleBatch: about 5 ns a point of 4 rays with AVX-512, where
// drawn point by point they took about 50), then turns each point's samples into
// directions about its frame and writes the rays. The arithmetic is the same either way,
// and so are the rays, bit for bit, on every ISA.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "../core/ray.h"
#include "../core/vec.h"
#include "sample_batch.h"
#include "sampler.h"
#include "scatter.h"

namespace tandem {

class AoRayMaker {
public:
    void clear() {
        points_.clear();
        rays_ = 0;
    }

    // n rays from `origin` about the shading normal ns, kept above the geometric normal ng
    // (same side): samples 0..n-1 of `stream` for pixel sample `sample_index`. `crossings`:
    // the alpha surfaces each may still cross.
    void add(const SampleStream& stream, std::uint32_t sample_index, std::uint32_t n, const Vec3f& origin,
             const Vec3f& ns, const Vec3f& ng, std::uint8_t crossings) {
        const CosineFrame frame(ns);
        points_.push_back({frame.t, frame.b, frame.n, ng, origin, stream.replica(sample_index),
                           SampleStream::point_index(sample_index, 0, n), n, crossings});
        rays_ += n;
    }

    std::size_t size() const { return rays_; }

    // Every ray added, in the order added, of length tmax, into `rays` and `crossings`
    // (replacing what they held).
    void make(float tmax, std::vector<Ray>& rays, std::vector<std::uint8_t>& crossings) {
        draw_directions();
        rays.resize(rays_);
        crossings.resize(rays_);
        std::size_t k = 0;
        for (const Point& p : points_) {
            for (std::uint32_t j = 0; j < p.rays; ++j, ++k) {
                rays[k] = {p.origin, {dir_[0][k], dir_[1][k], dir_[2][k]}, 0.0f, tmax};
                crossings[k] = p.crossings;
            }
        }
    }

private:
    struct Point {
        Vec3f t, b, n;  // the cosine frame about the shading normal
        Vec3f ng;
        Vec3f origin;
        SampleStream::Scramble replica;
        std::uint32_t first_index;  // of its samples in the replica
        std::uint32_t rays;
        std::uint8_t crossings;
    };

    void draw_directions() {
        samples_.resize(rays_);
        for (std::vector<float>& v : dir_) v.resize(rays_);
        std::size_t k = 0;
        for (const Point& p : points_) {
            for (std::uint32_t j = 0; j < p.rays; ++j, ++k) samples_.set(k, p.replica, p.first_index + j);
        }
        samples_.draw();
        k = 0;
        for (const Point& p : points_) {
            directions(p, samples_.u1() + k, samples_.u2() + k, dir_[0].data() + k, dir_[1].data() + k,
                       dir_[2].data() + k);
            k += p.rays;
        }
    }

    // One point's directions: the frame in locals and the arrays restrict, so the compiler
    // knows the stores leave the inputs alone, and vectorizes the loop.
    static void directions(const Point& p, const float* __restrict u1, const float* __restrict u2,
                           float* __restrict x, float* __restrict y, float* __restrict z) {
        const Vec3f t = p.t, b = p.b, n = p.n, ng = p.ng;
        for (std::uint32_t j = 0; j < p.rays; ++j) {
            const Vec3f d = CosineFrame::direction_above(t, b, n, ng, u1[j], u2[j]);
            x[j] = d.x;
            y[j] = d.y;
            z[j] = d.z;
        }
    }

    std::vector<Point> points_;
    std::size_t rays_ = 0;
    SampleBatch samples_;        // per ray
    std::vector<float> dir_[3];  // per ray
};

}  // namespace tandem
