// Blender's light types with Cycles' conventions, and one sample of a light's direct
// light at a diffuse point. Each sample is exact in expectation; the integrator traces
// one shadow ray per light, diffuse point and pixel sample, so soft shadows converge
// over the samples of a pixel.
//
// Units of Light::emission (colour * power, converted by the exporter):
//   point, spot: radiant intensity in W/sr (Cycles: P / (4 pi)); a light of radius r is
//                a disk facing the shading point (Cycles' "soft falloff", its default) or
//                a sphere, of radiance intensity / (pi r^2). The spot cone only masks it.
//   sun:         irradiance in W/m^2 on a surface facing it; a sun of angular diameter
//                2a is a disk of directions of radiance irradiance / (pi sin^2 a).
//   area:        radiance in W/(m^2 sr) (Cycles: P / (pi A)), emitted on the side the
//                light faces (Blender's local -Z).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>

#include "../core/ray.h"
#include "../core/vec.h"
#include "scatter.h"

namespace tandem {

// Shadow rays stop just short of the light (relative to the segment, so scale-free): a
// light placed exactly on a surface must not be shadowed by that surface.
constexpr float kShadowRayEnd = 1.0f - 1.0f / 4096.0f;

enum class LightType : std::uint8_t { Point = 0, Spot = 1, Sun = 2, Area = 3 };

struct Light {
    LightType type = LightType::Point;
    Vec3f position{0.0f, 0.0f, 0.0f};    // point, spot, area: centre (unused by the sun)
    Vec3f direction{0.0f, 0.0f, -1.0f};  // spot, sun, area: unit, the way it shines (local -Z)
    Vec3f axis_u{1.0f, 0.0f, 0.0f};      // area: unit in-plane axes (local X and Y)
    Vec3f axis_v{0.0f, 1.0f, 0.0f};
    Vec3f emission{0.0f, 0.0f, 0.0f};    // per channel, in the unit of the type (see above)
    float radius = 0.0f;                 // point, spot
    bool sphere = false;                 // point, spot of radius > 0: a sphere, not a facing disk
    float cos_half_spot = -1.0f;         // spot: cos(spot size / 2)
    float spot_smooth = 0.0f;            // spot: 1 / ((1 - cos_half_spot) * blend); 0 = hard edge
    float sun_half_angle = 0.0f;         // sun: half its angular diameter, radians
    float size_u = 0.0f, size_v = 0.0f;  // area: extents along axis_u and axis_v
    bool ellipse = false;                // area: disk or ellipse inside the size_u x size_v box
    bool cast_shadow = true;
    // Which scattering it lights (Cycles' ray visibility Diffuse, Glossy, Transmission): the
    // diffuse base; metal and the specular layer (Glossy); glass, reflecting and refracting
    // (Glossy or Transmission: Cycles leaves a glass closure out only when both are off).
    bool lights_diffuse = true;
    bool lights_glossy = true;
    bool lights_transmission = true;
    // Its shape is seen by camera rays (Cycles' Camera visibility; off by default there), and
    // by ideal reflections and refractions where it lights glossy and transmission.
    bool seen_by_camera = false;
    // The reflections and refractions rough points sample see its shape too, and their
    // light and the light sample's are weighted against each other (Cycles' Multiple
    // Importance, on by default); off: only light sampling finds it from those points.
    // (Diffuse points find lights by light sampling alone, which suits their broad lobe.)
    bool mis = true;
    // Whether rough rays see it and are weighted against its light samples: with Multiple
    // Importance, and only for a light that casts shadows (a ray cannot see a light past
    // the surfaces that a shadowless light shines through).
    bool weighs_rough_rays() const { return mis && cast_shadow && has_shape(); }

    // Whether a sample depends on the 2D sample point (false: a point, spot or sun of size 0).
    bool is_soft() const {
        switch (type) {
            case LightType::Point:
            case LightType::Spot: return radius > 0.0f;
            case LightType::Sun: return sun_half_angle > 0.0f;
            case LightType::Area: return true;
        }
        return false;
    }
    float area() const { return size_u * size_v * (ellipse ? 0.25f * std::numbers::pi_v<float> : 1.0f); }
    // Whether rays can see it (light_seen): a point or spot of some radius, a sun of some angle, an area light.
    bool has_shape() const {
        switch (type) {
            case LightType::Point:
            case LightType::Spot: return radius > 0.0f;
            case LightType::Sun: return sun_half_angle > 0.0f;
            case LightType::Area: return area() > 0.0f;
        }
        return false;
    }
};

// One sample of a light at a shading point: the shadow ray and the point's radiance
// weight * emission * scale / pi (a Lambertian surface of weight albedo).
struct LightSample {
    Vec3f to_light;  // shadow-ray direction: to the sampled light point (t in [0, tmax]) or, for the sun, unit
    float tmax = kShadowRayEnd;
    float scale = 0.0f;
};

namespace light_detail {

// Uniform direction in the cone of axis `w` (unit) with 1 - cos(half angle) = one_minus_cos.
inline Vec3f uniform_cone(const Vec3f& w, float one_minus_cos, float u1, float u2) {
    const float t = u1 * one_minus_cos;  // 1 - cos(theta), exact for small cones
    const float cos_theta = 1.0f - t;
    const float sin_theta = std::sqrt(std::max(0.0f, t * (2.0f - t)));
    const float phi = 2.0f * std::numbers::pi_v<float> * u2;
    Vec3f a, b;
    orthonormal_basis(w, a, b);
    return a * (sin_theta * std::cos(phi)) + b * (sin_theta * std::sin(phi)) + w * cos_theta;
}

// 1 - cos(theta) from sin^2(theta), without cancellation for small angles.
inline float one_minus_cos_from_sin2(float sin2) { return sin2 / (1.0f + std::sqrt(std::max(0.0f, 1.0f - sin2))); }

// Cycles' spot mask: smoothstep((cos - cos_half) * smooth), a step when blend is 0.
inline float spot_mask(const Light& light, const Vec3f& light_to_point_unit) {
    const float c = dot(light_to_point_unit, light.direction);
    if (light.spot_smooth == 0.0f) return c > light.cos_half_spot ? 1.0f : 0.0f;
    const float f = std::clamp((c - light.cos_half_spot) * light.spot_smooth, 0.0f, 1.0f);
    return f * f * (3.0f - 2.0f * f);
}

// The light must be in front of the surface itself (no light through it) and of the
// shading normal, which sets the cosine.
inline bool faces(const Vec3f& ns, const Vec3f& ng, const Vec3f& to_light) {
    return dot(ns, to_light) > 0.0f && dot(ng, to_light) > 0.0f;
}

}  // namespace light_detail

// A sample of `light` at the point `origin` (shading normal ns, geometric normal ng, both
// on the lit side) from (u1, u2) in [0, 1)^2; false when it adds nothing.
inline bool sample_light(const Light& light, const Vec3f& origin, const Vec3f& ns, const Vec3f& ng, float u1, float u2,
                         LightSample& out) {
    using namespace light_detail;
    out.tmax = kShadowRayEnd;
    switch (light.type) {
        case LightType::Point:
        case LightType::Spot: {
            const bool spot = light.type == LightType::Spot;
            const Vec3f to_centre = light.position - origin;
            const float d2 = dot(to_centre, to_centre);
            if (!(d2 > 0.0f)) return false;
            const float r = light.radius;
            if (r == 0.0f) {
                // A true point: Lambert albedo / pi * I * cos / d^2, with cos = dot(n, l) / d.
                const float cos_theta = dot(ns, to_centre);
                if (!(cos_theta > 0.0f) || !(dot(ng, to_centre) > 0.0f)) return false;
                out.to_light = to_centre;
                out.scale = cos_theta / (d2 * std::sqrt(d2));
                if (spot) out.scale *= spot_mask(light, -to_centre / std::sqrt(d2));
                return out.scale > 0.0f;
            }
            const float d = std::sqrt(d2);
            const Vec3f light_n = -to_centre / d;  // from the light's centre to the point
            if (!light.sphere) {
                // A disk of radius r facing the point, radiance I / (pi r^2), sampled by area:
                // scale = I-relative radiance * cos_s * cos_l * area / t^2 = cos_s * cos_l / t^2.
                float x, y;
                concentric_disk(u1, u2, x, y);
                Vec3f a, b;
                orthonormal_basis(light_n, a, b);
                const Vec3f to = to_centre + (a * x + b * y) * r;
                if (!faces(ns, ng, to)) return false;
                const float t2 = dot(to, to);
                const float t = std::sqrt(t2);
                const float cos_l = -dot(light_n, to) / t;
                if (!(cos_l > 0.0f)) return false;
                out.to_light = to;
                out.scale = dot(ns, to) * cos_l / (t2 * t);
                if (spot) out.scale *= spot_mask(light, -to / t);
                return out.scale > 0.0f;
            }
            // A sphere of radius r, radiance I / (pi r^2).
            const float r2 = r * r;
            Vec3f dir;
            float t;
            if (d2 > r2) {
                // Outside: uniform in the cone the sphere subtends; pdf = 1 / (2 pi (1 - cos max)).
                const float one_minus_cos = one_minus_cos_from_sin2(r2 / d2);
                dir = uniform_cone(-light_n, one_minus_cos, u1, u2);
                if (!faces(ns, ng, dir)) return false;
                const float proj = dot(dir, to_centre);
                t = proj - std::sqrt(std::max(0.0f, r2 - d2 + proj * proj));
                out.scale = dot(ns, dir) * 2.0f * one_minus_cos / r2;
                if (spot) out.scale *= spot_mask(light, -dir);
            } else {
                // Inside: every direction sees the sphere; cosine-weighted, so cos / pdf = pi.
                // Below the surface (a bent normal's) no light comes, as for the other lights.
                dir = cosine_about(u1, u2, ns);
                if (!faces(ns, ng, dir)) return false;
                const float proj = dot(dir, to_centre);
                t = proj + std::sqrt(std::max(0.0f, r2 - d2 + proj * proj));
                out.scale = 1.0f / r2;
            }
            if (!(t > 0.0f)) return false;
            out.to_light = dir * t;
            return out.scale > 0.0f;
        }
        case LightType::Sun: {
            const Vec3f to_sun = -light.direction;
            out.tmax = kInfinity;
            const float half = light.sun_half_angle;
            if (half == 0.0f) {
                if (!faces(ns, ng, to_sun)) return false;
                out.to_light = to_sun;
                out.scale = dot(ns, to_sun);
                return true;
            }
            // Uniform in the sun's cone; radiance E / (pi sin^2 half), pdf 1 / (2 pi (1 - cos half)).
            const float s = std::sin(half);
            const float one_minus_cos = 2.0f * std::sin(0.5f * half) * std::sin(0.5f * half);
            const Vec3f dir = uniform_cone(to_sun, one_minus_cos, u1, u2);
            if (!faces(ns, ng, dir)) return false;
            out.to_light = dir;
            out.scale = dot(ns, dir) * 2.0f * one_minus_cos / (s * s);
            return out.scale > 0.0f;
        }
        case LightType::Area: {
            const float area = light.area();
            if (!(area > 0.0f)) return false;
            float x, y;  // in [-1/2, 1/2]^2: the rectangle, or the ellipse inscribed in it
            if (light.ellipse) {
                concentric_disk(u1, u2, x, y);
                x *= 0.5f;
                y *= 0.5f;
            } else {
                x = u1 - 0.5f;
                y = u2 - 0.5f;
            }
            const Vec3f to =
                light.position + light.axis_u * (x * light.size_u) + light.axis_v * (y * light.size_v) - origin;
            // One-sided: the point must lie on the side the light faces.
            const float cos_l_t = -dot(light.direction, to);
            if (!(cos_l_t > 0.0f) || !faces(ns, ng, to)) return false;
            const float t2 = dot(to, to);
            // Uniform by area (pdf 1 / A): scale = cos_s * cos_l * A / t^2.
            out.to_light = to;
            out.scale = dot(ns, to) * cos_l_t * area / (t2 * t2);
            return out.scale > 0.0f && std::isfinite(out.scale);
        }
    }
    return false;
}

// The density per solid angle with which sample_light draws the unit direction `dir` from
// `origin` toward a point `distance` away on the light, for multiple importance sampling:
// area lights and disks facing the point uniformly by area (distance^2 / (cos_l A)), a
// sphere seen from outside and a sun of some angle uniformly in their cones. 0 where
// sample_light draws no such density (deltas; from inside a sphere it samples about the
// shading normal, and within a facing disk's radius of its centre it has no disk to face):
// light sampling alone finds those.
inline float light_pdf(const Light& light, const Vec3f& origin, const Vec3f& dir, float distance) {
    using namespace light_detail;
    constexpr float kPi = std::numbers::pi_v<float>;
    switch (light.type) {
        case LightType::Point:
        case LightType::Spot: {
            const float r = light.radius;
            if (!(r > 0.0f)) return 0.0f;
            const Vec3f to_centre = light.position - origin;
            const float d2 = dot(to_centre, to_centre);
            if (!(d2 > r * r)) return 0.0f;
            if (light.sphere) return 1.0f / (2.0f * kPi * one_minus_cos_from_sin2(r * r / d2));
            // The disk faces the origin: its normal is along to_centre.
            const float cos_l = dot(dir, to_centre) / std::sqrt(d2);
            if (!(cos_l > 0.0f)) return 0.0f;
            return distance * distance / (cos_l * kPi * r * r);
        }
        case LightType::Sun: {
            const float half = light.sun_half_angle;
            if (!(half > 0.0f)) return 0.0f;
            const float one_minus_cos = 2.0f * std::sin(0.5f * half) * std::sin(0.5f * half);
            return 1.0f / (2.0f * kPi * one_minus_cos);
        }
        case LightType::Area: {
            const float cos_l = -dot(light.direction, dir);
            const float area = light.area();
            if (!(cos_l > 0.0f) || !(area > 0.0f)) return 0.0f;
            return distance * distance / (cos_l * area);
        }
    }
    return 0.0f;
}

// What a ray sees of a light's shape: the radiance of the first point of it along the ray
// within (ray.tmin, t_end), or false. Lights are not geometry and block nothing, so a ray
// sees every light before the surface it hits (t_end), as Cycles' rays pass through the
// lights they meet; the sun, a disk of directions, only by a ray that `escaped` (hit
// nothing, whatever its own end, as Cycles' camera rays see it past the clip end). Shapes and radiance as sample_light takes them: a point or spot light
// of radius r is a disk facing the ray's origin (or a sphere) of radiance I / (pi r^2),
// the spot cone masking it; an area light is seen from the side it faces. A light without
// a shape (radius or angle 0) is never seen.
inline bool light_seen(const Light& light, const Ray& ray, float t_end, bool escaped, Vec3f& radiance,
                       float* t_seen = nullptr) {
    using namespace light_detail;
    constexpr float kPi = std::numbers::pi_v<float>;
    const Vec3f& o = ray.origin;
    const Vec3f& d = ray.dir;
    const auto within = [&](float t) { return t > ray.tmin && t < t_end; };
    switch (light.type) {
        case LightType::Point:
        case LightType::Spot: {
            const float r = light.radius;
            if (!(r > 0.0f)) return false;
            const Vec3f to_centre = light.position - o;
            const float dd = dot(d, d);
            float t;
            bool inside = false;
            if (light.sphere) {
                // |o + t d - c|^2 = r^2: from outside the near root, from inside the far one
                // (never the far one from outside: a ray continued past a surface inside the
                // sphere must not see it a second time).
                const float b = dot(d, to_centre) / dd;
                const Vec3f closest = to_centre - d * b;
                const float h2 = (r * r - dot(closest, closest)) / dd;
                if (!(h2 >= 0.0f)) return false;
                const float h = std::sqrt(h2);
                inside = dot(to_centre, to_centre) <= r * r;
                if (inside && !(b > 0.0f)) return false;  // Cycles: from inside, only toward the centre
                t = inside ? b + h : b - h;
            } else {
                // The disk through the centre facing the origin: t where the ray meets its plane.
                const float towards = dot(d, to_centre);
                if (!(towards > 0.0f)) return false;
                t = dot(to_centre, to_centre) / towards;
                const Vec3f off = d * t - to_centre;
                if (!(dot(off, off) <= r * r)) return false;
            }
            if (!within(t)) return false;
            if (t_seen) *t_seen = t;
            radiance = light.emission / (kPi * r * r);
            // The cone masks the light leaving toward the ray's origin (not seen from inside
            // a sphere, as sample_light and Cycles have it).
            if (light.type == LightType::Spot && !inside) radiance = radiance * spot_mask(light, -normalize(d));
            return max_component(radiance) > 0.0f;
        }
        case LightType::Sun: {
            const float half = light.sun_half_angle;
            if (!(half > 0.0f) || !escaped) return false;
            if (!(dot(normalize(d), -light.direction) >= std::cos(half))) return false;
            const float s = std::sin(half);
            radiance = light.emission / (kPi * s * s);
            if (t_seen) *t_seen = kInfinity;
            return true;
        }
        case LightType::Area: {
            const float facing = dot(d, light.direction);
            if (!(facing < 0.0f) || !(light.area() > 0.0f)) return false;  // one-sided: seen from the side it lights
            const float t = dot(light.position - o, light.direction) / facing;
            if (!within(t)) return false;
            const Vec3f off = o + d * t - light.position;
            const float x = dot(off, light.axis_u) / light.size_u, y = dot(off, light.axis_v) / light.size_v;
            const bool inside = light.ellipse ? 4.0f * (x * x + y * y) <= 1.0f
                                              : std::fabs(x) <= 0.5f && std::fabs(y) <= 0.5f;
            if (!inside) return false;
            if (t_seen) *t_seen = t;
            radiance = light.emission;
            return max_component(radiance) > 0.0f;
        }
    }
    return false;
}

}  // namespace tandem
