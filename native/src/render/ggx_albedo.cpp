#include "ggx_albedo.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace tandem {
namespace {

// E(roughness, mu) is the mean, over GGX's distribution of normals visible from wi
// (Heitz 2018, "Sampling the GGX Distribution of Visible Normals", in its polar form), of
// the weight G2 / G1 of wi reflected about the normal (0 where it leaves below the
// surface): the renderer's one-sample estimate, integrated. The quadrature runs over the
// unit disk that visible normals are drawn from, with radii crowded toward its rim, where
// the steep microfacets of a smooth surface map to a thin band that a uniform grid
// misses: u = 1 - (1 - t)^3 for t at the midpoints of [0, 1], weighted by du/dt. With 64 x 64
// points every entry is within 1e-3 of a 2048 x 2048 quadrature (5e-4 at 48 x 48), and
// the table fills in about 0.1 s.
constexpr int kRadialPoints = 64;
constexpr int kAngularPoints = 64;
constexpr double kRimCrowding = 3.0;

// Cycles' tables clamp both coordinates of their grid to at least this, which keeps the
// view direction off the horizon and alpha off 0.
constexpr double kGridFloor = 1e-4;

double grid_coordinate(int i) {
    return std::clamp(static_cast<double>(i) / (GgxAlbedoTable::kSize - 1), kGridFloor, 1.0);
}

double smith_lambda(double alpha2, double cos_n) {
    const double cos2 = cos_n * cos_n;
    return 0.5 * (std::sqrt(1.0 + alpha2 * std::max(0.0, 1.0 - cos2) / cos2) - 1.0);
}

// The quadrature's points on the unit disk (polar), with their weights.
struct DiskQuadrature {
    double radius[kRadialPoints], weight[kRadialPoints];
    double cos_phi[kAngularPoints], sin_phi[kAngularPoints];

    DiskQuadrature() {
        for (int i = 0; i < kRadialPoints; ++i) {
            const double t = (i + 0.5) / kRadialPoints;
            radius[i] = std::sqrt(1.0 - std::pow(1.0 - t, kRimCrowding));
            weight[i] = kRimCrowding * std::pow(1.0 - t, kRimCrowding - 1.0);
        }
        for (int j = 0; j < kAngularPoints; ++j) {
            const double phi = 2.0 * std::numbers::pi * (j + 0.5) / kAngularPoints;
            cos_phi[j] = std::cos(phi);
            sin_phi[j] = std::sin(phi);
        }
    }
};

double single_scatter_albedo(const DiskQuadrature& q, double roughness, double mu) {
    const double alpha = roughness * roughness, alpha2 = alpha * alpha;
    // wi = (wx, 0, mu) in the frame of the normal, stretched to unit roughness: (sx, 0, sz).
    const double wx = std::sqrt(std::max(0.0, 1.0 - mu * mu));
    const double stretched = std::hypot(alpha * wx, mu);
    const double sx = alpha * wx / stretched, sz = mu / stretched;
    // The disk's axes: t1 = (0, 1, 0) (or (1, 0, 0) at normal incidence) and
    // t2 = stretched wi x t1; its lower half is squashed to what wi sees.
    const bool normal_incidence = !(sx > 0.0);
    const double t2x = normal_incidence ? 0.0 : -sz, t2y = normal_incidence ? sz : 0.0, t2z = normal_incidence ? 0.0 : sx;
    const double squash = 0.5 * (1.0 + sz);
    const double lambda_i = smith_lambda(alpha2, mu);
    double sum = 0.0;
    for (int i = 0; i < kRadialPoints; ++i) {
        double ring = 0.0;
        for (int j = 0; j < kAngularPoints; ++j) {
            const double p1 = q.radius[i] * q.cos_phi[j];
            const double p2 = (1.0 - squash) * std::sqrt(std::max(0.0, 1.0 - p1 * p1)) + squash * q.radius[i] * q.sin_phi[j];
            const double up = std::sqrt(std::max(0.0, 1.0 - p1 * p1 - p2 * p2));
            // The visible normal in the stretched frame, then stretched back to roughness alpha.
            const double hx = (normal_incidence ? p1 : 0.0) + p2 * t2x + up * sx;
            const double hy = (normal_incidence ? 0.0 : p1) + p2 * t2y;
            const double hz = p2 * t2z + up * sz;
            const double ex = alpha * hx, ey = alpha * hy, ez = std::max(0.0, hz);
            const double length = std::sqrt(ex * ex + ey * ey + ez * ez);
            const double cos_hi = (ex * wx + ez * mu) / length;
            const double cos_o = 2.0 * cos_hi * ez / length - mu;
            if (cos_hi > 0.0 && cos_o > 0.0) ring += (1.0 + lambda_i) / (1.0 + lambda_i + smith_lambda(alpha2, cos_o));
        }
        sum += q.weight[i] * ring;
    }
    return sum / (static_cast<double>(kRadialPoints) * kAngularPoints);
}

// Linear interpolation between the entries of `row` at x in [0, 1] (Cycles' lookup_table_read).
float lerp_row(const float* row, float x) {
    const float at = std::clamp(x, 0.0f, 1.0f) * static_cast<float>(GgxAlbedoTable::kSize - 1);
    const int index = std::min(static_cast<int>(at), GgxAlbedoTable::kSize - 1);
    const int next = std::min(index + 1, GgxAlbedoTable::kSize - 1);
    const float t = at - static_cast<float>(index);
    return (1.0f - t) * row[index] + t * row[next];
}

}  // namespace

GgxAlbedoTable::GgxAlbedoTable() {
    const DiskQuadrature quadrature;
    for (int m = 0; m < kSize; ++m) {
        for (int r = 0; r < kSize; ++r) {
            const double e = single_scatter_albedo(quadrature, grid_coordinate(r), grid_coordinate(m));
            directional_[m][r] = static_cast<float>(std::min(1.0, e));
        }
    }
    // E_avg = 2 * integral of E(mu) mu dmu over [0, 1], by the trapezoid rule on the grid
    // of cosines (the integrand is smooth and vanishes at mu = 0).
    const double step = 1.0 / (kSize - 1);
    for (int r = 0; r < kSize; ++r) {
        double sum = 0.0;
        for (int m = 0; m < kSize; ++m) {
            const double mu = m * step;
            const double weight = (m == 0 || m == kSize - 1) ? 0.5 : 1.0;
            sum += weight * 2.0 * mu * directional_[m][r];
        }
        average_[r] = static_cast<float>(std::min(1.0, sum * step));
    }
}

const GgxAlbedoTable& GgxAlbedoTable::get() {
    static const GgxAlbedoTable table;  // thread-safe initialization, once
    return table;
}

float GgxAlbedoTable::directional(float roughness, float mu) const {
    // Cycles' lookup_table_read_2D: linear in roughness within the two rows of cosines
    // around mu, then linear between them.
    const float at = std::clamp(mu, 0.0f, 1.0f) * static_cast<float>(kSize - 1);
    const int index = std::min(static_cast<int>(at), kSize - 1);
    const int next = std::min(index + 1, kSize - 1);
    const float t = at - static_cast<float>(index);
    return (1.0f - t) * lerp_row(directional_[index], roughness) + t * lerp_row(directional_[next], roughness);
}

float GgxAlbedoTable::average(float roughness) const { return lerp_row(average_, roughness); }

Vec3f ggx_multiscatter_scale(float roughness, float mu, const Vec3f& f_avg) {
    const GgxAlbedoTable& table = GgxAlbedoTable::get();
    const float e = table.directional(roughness, mu);
    const float e_avg = table.average(roughness);
    if (!(e > 0.0f)) return Vec3f(1.0f);
    const float missing = (1.0f - e) / e;
    Vec3f scale;
    for (int c = 0; c < 3; ++c) {
        const float f_ms = f_avg[c] * e_avg / (1.0f - f_avg[c] * (1.0f - e_avg));
        scale[c] = 1.0f + f_ms * missing;
    }
    return scale;
}

}  // namespace tandem
