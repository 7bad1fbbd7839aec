#include "ggx_albedo.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

#include "../core/parallel.h"
#include "microfacet.h"

namespace tandem {
namespace {

// E is the mean, over GGX's distribution of normals visible from wi (Heitz 2018,
// "Sampling the GGX Distribution of Visible Normals", in its polar form), of the weight
// of wi scattered about the normal: G2 / G1 times the Fresnel factor of the branch (0
// where the direction leaves on the wrong side): the renderer's one-sample estimate,
// integrated. The quadrature runs over the unit disk that visible normals are drawn
// from, with radii crowded toward its rim, where the steep microfacets of a smooth surface
// map to a thin band that a uniform grid misses: u = 1 - (1 - t)^3 for t at the midpoints
// of [0, 1], weighted by du/dt.
constexpr double kRimCrowding = 3.0;
// Points per disk axis. Metal: every entry within 1e-3 of a 2048 x 2048 quadrature (5e-4 at
// 48 x 48); the 1,024 entries fill in about 0.06 s. Glass: 8,192 entries, each costlier,
// within 2.5e-3 of a 128 x 128 quadrature at 48 x 48 (5e-3 at 32 x 32; the worst where
// light leaves a dense medium through a very rough boundary), about 0.5 s of one core,
// spread over all of them.
constexpr int kMetalPoints = 64;
constexpr int kGlassPoints = 48;
// The specular layer's entries are means of a bounded, smooth factor, like glass's.
constexpr int kSpecularLayerPoints = 48;

// Cycles' tables clamp the grid's roughness and cosine to at least this (which keeps the
// view direction off the horizon and alpha off 0), and its IOR coordinate to [1e-4, 0.99].
constexpr double kGridFloor = 1e-4;
constexpr double kIorCoordinateCeiling = 0.99;

double grid_coordinate(int i, int size) { return std::clamp(static_cast<double>(i) / (size - 1), kGridFloor, 1.0); }

// The relative IOR of IOR coordinate z (Cycles' ior_parametrization: F0 = z^4, so the
// common IORs 1-2 get most of the grid).
double ior_of_coordinate(int i, int size) {
    const double z = std::clamp(static_cast<double>(i) / (size - 1), kGridFloor, kIorCoordinateCeiling);
    const double root_f0 = z * z;
    return (1.0 + root_f0) / (1.0 - root_f0);
}

// The quadrature's points on the unit disk (polar), with their weights.
class DiskQuadrature {
public:
    explicit DiskQuadrature(int points) : points_(points) {
        for (int i = 0; i < points; ++i) {
            const double t = (i + 0.5) / points;
            radius_.push_back(std::sqrt(1.0 - std::pow(1.0 - t, kRimCrowding)));
            weight_.push_back(kRimCrowding * std::pow(1.0 - t, kRimCrowding - 1.0));
            weight_sum_ += weight_.back();
            const double phi = 2.0 * std::numbers::pi * (i + 0.5) / points;
            cos_phi_.push_back(std::cos(phi));
            sin_phi_.push_back(std::sin(phi));
        }
    }

    // The mean over GGX(roughness)'s normals visible from wi = (sqrt(1 - mu^2), 0, mu)
    // (normal (0, 0, 1)) of weight(cos_hi, h_z, alpha2): wi's cosine to the normal h and h's
    // z component, which fix the z of every direction scattered about h.
    template <class Weight>
    double mean(double roughness, double mu, Weight&& weight) const {
        const double alpha = roughness * roughness, alpha2 = alpha * alpha;
        // wi stretched to unit roughness: (sx, 0, sz).
        const double wx = std::sqrt(std::max(0.0, 1.0 - mu * mu));
        const double stretched = std::hypot(alpha * wx, mu);
        const double sx = alpha * wx / stretched, sz = mu / stretched;
        // The disk's axes: t1 = (0, 1, 0) (or (1, 0, 0) at normal incidence) and t2 =
        // stretched wi x t1; its lower half is squashed to the part of it wi sees.
        const bool normal_incidence = !(sx > 0.0);
        const double t2x = normal_incidence ? 0.0 : -sz, t2y = normal_incidence ? sz : 0.0;
        const double t2z = normal_incidence ? 0.0 : sx;
        const double squash = 0.5 * (1.0 + sz);
        double sum = 0.0;
        for (int i = 0; i < points_; ++i) {
            double ring = 0.0;
            for (int j = 0; j < points_; ++j) {
                const double p1 = radius_[i] * cos_phi_[j];
                const double p2 =
                    (1.0 - squash) * std::sqrt(std::max(0.0, 1.0 - p1 * p1)) + squash * radius_[i] * sin_phi_[j];
                const double up = std::sqrt(std::max(0.0, 1.0 - p1 * p1 - p2 * p2));
                // The visible normal in the stretched frame, then stretched back to alpha.
                const double hx = (normal_incidence ? p1 : 0.0) + p2 * t2x + up * sx;
                const double hy = (normal_incidence ? 0.0 : p1) + p2 * t2y;
                const double ex = alpha * hx, ey = alpha * hy, ez = std::max(0.0, p2 * t2z + up * sz);
                const double length = std::sqrt(ex * ex + ey * ey + ez * ez);
                const double cos_hi = (ex * wx + ez * mu) / length;
                if (cos_hi > 0.0) ring += weight(cos_hi, ez / length, alpha2);
            }
            sum += weight_[i] * ring;
        }
        // Over the weights' own sum (the midpoint rule's 1 - 1 / (4 points^2) rather than 1),
        // so a weight of 1 everywhere gives exactly 1.
        return sum / (weight_sum_ * points_);
    }

private:
    int points_;
    double weight_sum_ = 0.0;
    std::vector<double> radius_, weight_, cos_phi_, sin_phi_;
};

// G2 / G1(wi) of a direction at cosine `cos_o` (> 0, either side) to the normal, with
// wi's Lambda given (microfacet.h's ggx_sampled_weight, wi's part computed once per entry).
double sampled_weight(double lambda_i, double alpha2, double cos_o) {
    return (1.0 + lambda_i) / (1.0 + lambda_i + ggx_lambda(alpha2, cos_o));
}

// E of a GGX reflector with Fresnel 1.
double metal_albedo(const DiskQuadrature& q, double roughness, double mu) {
    const double lambda_i = ggx_lambda(roughness * roughness * roughness * roughness, mu);
    return q.mean(roughness, mu, [&](double cos_hi, double h_z, double alpha2) {
        const double cos_o = 2.0 * cos_hi * h_z - mu;
        return cos_o > 0.0 ? sampled_weight(lambda_i, alpha2, cos_o) : 0.0;
    });
}

// E of a GGX dielectric boundary of relative IOR `ior` (n_transmitted / n_incident):
// reflected with the Fresnel factor F, refracted with 1 - F (TIR: F = 1), untinted.
// Straight through a boundary of IOR ~1 the refraction is a delta of weight 1 - F, as the
// renderer (and Cycles) take it.
double glass_albedo(const DiskQuadrature& q, double roughness, double mu, double ior) {
    const double lambda_i = ggx_lambda(roughness * roughness * roughness * roughness, mu);
    const double eta = 1.0 / ior;  // n_incident / n_transmitted
    const bool straight = std::fabs(ior - 1.0) < kStraightRefractionEta;
    return q.mean(roughness, mu, [&](double cos_hi, double h_z, double alpha2) {
        const double f = fresnel_dielectric(cos_hi, eta);
        double w = 0.0;
        const double cos_r = 2.0 * cos_hi * h_z - mu;
        if (cos_r > 0.0) w += f * sampled_weight(lambda_i, alpha2, cos_r);
        const double sin2_t = eta * eta * (1.0 - cos_hi * cos_hi);
        if (f < 1.0 && sin2_t < 1.0) {
            // The refracted direction's z: -eta mu + (eta cos_hi - cos_t) h_z.
            const double cos_t = -eta * mu + (eta * cos_hi - std::sqrt(1.0 - sin2_t)) * h_z;
            if (cos_t < 0.0) w += (1.0 - f) * (straight ? 1.0 : sampled_weight(lambda_i, alpha2, -cos_t));
        }
        return w;
    });
}

// S of the specular layer: the mean of the real Fresnel factor's interpolation between its
// value at normal incidence and 1, over the normals that reflect wi above the surface
// (Cycles counts the others as 0 too: its table is a mean over samples, with those that
// leave below the surface giving 0).
double specular_layer_interpolation(const DiskQuadrature& q, double roughness, double mu, double ior) {
    const double eta = 1.0 / ior;  // n_incident / n_layer
    const double f0 = ((ior - 1.0) / (ior + 1.0)) * ((ior - 1.0) / (ior + 1.0));
    return q.mean(roughness, mu, [&](double cos_hi, double h_z, double) {
        const double cos_o = 2.0 * cos_hi * h_z - mu;
        if (!(cos_o > 0.0)) return 0.0;
        return std::clamp((fresnel_dielectric(cos_hi, eta) - f0) / (1.0 - f0), 0.0, 1.0);
    });
}

// 2 * integral of E(mu) mu dmu over [0, 1] by the trapezoid rule on a grid of `size`
// cosines (E at index m is e(m)); the integrand is smooth and vanishes at mu = 0.
template <class Entry>
float hemispherical_average(int size, Entry&& e) {
    const double step = 1.0 / (size - 1);
    double sum = 0.0;
    for (int m = 0; m < size; ++m) sum += (m == 0 || m == size - 1 ? 0.5 : 1.0) * 2.0 * m * step * e(m);
    return static_cast<float>(std::min(1.0, sum * step));
}

// x clamped to [0, 1], NaN to 0 (Cycles' saturatef): converting NaN to int is undefined.
float saturate(float x) { return x > 0.0f ? std::min(x, 1.0f) : 0.0f; }

// Where x in [0, 1] falls on a grid of `size` points: the points below and above it and
// the fraction between them (Cycles' lookup_table_read).
struct GridStep {
    int index, next;
    float t;
};
GridStep grid_step(float x, int size) {
    const float at = saturate(x) * static_cast<float>(size - 1);
    const int index = std::min(static_cast<int>(at), size - 1);
    return {index, std::min(index + 1, size - 1), at - static_cast<float>(index)};
}

// Linear interpolation between the `size` entries of `row` at x.
float lerp_row(const float* row, int size, float x) {
    const GridStep s = grid_step(x, size);
    return (1.0f - s.t) * row[s.index] + s.t * row[s.next];
}

// Bilinear in (x, y) over a size x size block of rows of x (Cycles' lookup_table_read_2D).
float lerp_block(const float* block, int size, float x, float y) {
    const GridStep s = grid_step(y, size);
    return (1.0f - s.t) * lerp_row(block + s.index * size, size, x) + s.t * lerp_row(block + s.next * size, size, x);
}

// Trilinear over size blocks of [y][x] (Cycles' lookup_table_read_3D).
float lerp_blocks(const float* blocks, int size, float x, float y, float z) {
    const GridStep s = grid_step(z, size);
    const int block = size * size;
    return (1.0f - s.t) * lerp_block(blocks + s.index * block, size, x, y) +
           s.t * lerp_block(blocks + s.next * block, size, x, y);
}

// Which of the glass tables a relative IOR reads (0: above 1, 1: below, as its inverse)
// and its IOR coordinate there (Cycles': F0 at normal incidence to the 1/4).
struct IorLookup {
    int side;
    float z;
};
IorLookup ior_lookup(float ior) {
    const int side = ior < 1.0f ? 1 : 0;
    const float above = side ? 1.0f / ior : ior;
    return {side, std::sqrt(std::fabs((above - 1.0f) / (above + 1.0f)))};
}

Vec3f multiscatter_scale(float e, float e_avg, const Vec3f& f_avg) {
    if (!(e > 0.0f)) return Vec3f(1.0f);
    const float missing = (1.0f - e) / e;
    Vec3f scale;
    for (int c = 0; c < 3; ++c) {
        const float f_ms = f_avg[c] * e_avg / (1.0f - f_avg[c] * (1.0f - e_avg));
        scale[c] = 1.0f + f_ms * missing;
    }
    return scale;
}

}  // namespace

GgxAlbedoTable::GgxAlbedoTable() {
    const DiskQuadrature quadrature(kMetalPoints);
    for (int m = 0; m < kSize; ++m) {
        for (int r = 0; r < kSize; ++r) {
            const double e = metal_albedo(quadrature, grid_coordinate(r, kSize), grid_coordinate(m, kSize));
            directional_[m][r] = static_cast<float>(std::min(1.0, e));
        }
    }
    for (int r = 0; r < kSize; ++r) average_[r] = hemispherical_average(kSize, [&](int m) { return directional_[m][r]; });
}

const GgxAlbedoTable& GgxAlbedoTable::get() {
    static const GgxAlbedoTable table;  // thread-safe initialization, once
    return table;
}

float GgxAlbedoTable::directional(float roughness, float mu) const {
    return lerp_block(&directional_[0][0], kSize, roughness, mu);
}

float GgxAlbedoTable::average(float roughness) const { return lerp_row(average_, kSize, roughness); }

GgxGlassAlbedoTable::GgxGlassAlbedoTable() {
    const DiskQuadrature quadrature(kGlassPoints);
    // One task per (side, IOR, cosine) row of roughnesses, over all cores: the entries
    // do not depend on each other, so the table is the same for any thread count.
    constexpr int kRows = 2 * kSize * kSize;
    parallel_chunks(kRows, 1, 0, [&](std::size_t begin, std::size_t end, unsigned) {
        for (std::size_t row = begin; row < end; ++row) {
            const int side = static_cast<int>(row) / (kSize * kSize);
            const int z = static_cast<int>(row) / kSize % kSize, m = static_cast<int>(row) % kSize;
            const double ior = ior_of_coordinate(z, kSize);
            for (int r = 0; r < kSize; ++r) {
                const double e = glass_albedo(quadrature, grid_coordinate(r, kSize), grid_coordinate(m, kSize),
                                              side == 0 ? ior : 1.0 / ior);
                directional_[side][z][m][r] = static_cast<float>(std::min(1.0, e));
            }
        }
    });
    for (int side = 0; side < 2; ++side) {
        for (int z = 0; z < kSize; ++z) {
            for (int r = 0; r < kSize; ++r) {
                average_[side][z][r] = hemispherical_average(kSize, [&](int m) { return directional_[side][z][m][r]; });
            }
        }
    }
}

const GgxGlassAlbedoTable& GgxGlassAlbedoTable::get() {
    static const GgxGlassAlbedoTable table;
    return table;
}

float GgxGlassAlbedoTable::directional(float roughness, float mu, float ior) const {
    const IorLookup at = ior_lookup(ior);
    return lerp_blocks(&directional_[at.side][0][0][0], kSize, roughness, mu, at.z);
}

float GgxGlassAlbedoTable::average(float roughness, float ior) const {
    const IorLookup at = ior_lookup(ior);
    return lerp_block(&average_[at.side][0][0], kSize, roughness, at.z);
}

GgxSpecularLayerTable::GgxSpecularLayerTable() {
    const DiskQuadrature quadrature(kSpecularLayerPoints);
    // One task per (IOR, cosine) row of roughnesses, as the glass table.
    constexpr int kRows = kSize * kSize;
    parallel_chunks(kRows, 1, 0, [&](std::size_t begin, std::size_t end, unsigned) {
        for (std::size_t row = begin; row < end; ++row) {
            const int z = static_cast<int>(row) / kSize, m = static_cast<int>(row) % kSize;
            const double ior = ior_of_coordinate(z, kSize);
            for (int r = 0; r < kSize; ++r) {
                const double s = specular_layer_interpolation(quadrature, grid_coordinate(r, kSize),
                                                              grid_coordinate(m, kSize), ior);
                entries_[z][m][r] = static_cast<float>(std::clamp(s, 0.0, 1.0));
            }
        }
    });
}

const GgxSpecularLayerTable& GgxSpecularLayerTable::get() {
    static const GgxSpecularLayerTable table;
    return table;
}

float GgxSpecularLayerTable::mean_interpolation(float roughness, float mu, float ior) const {
    // Cycles' coordinate of the layer's IOR, whichever side of 1 it lies.
    const float z = std::sqrt(std::fabs((ior - 1.0f) / (ior + 1.0f)));
    return lerp_blocks(&entries_[0][0][0], kSize, roughness, mu, z);
}

Vec3f ggx_multiscatter_scale(float roughness, float mu, const Vec3f& f_avg) {
    const GgxAlbedoTable& table = GgxAlbedoTable::get();
    return multiscatter_scale(table.directional(roughness, mu), table.average(roughness), f_avg);
}

Vec3f ggx_glass_multiscatter_scale(float roughness, float mu, float ior, const Vec3f& tint) {
    const GgxGlassAlbedoTable& table = GgxGlassAlbedoTable::get();
    return multiscatter_scale(table.directional(roughness, mu, ior), table.average(roughness, ior), tint);
}

}  // namespace tandem
