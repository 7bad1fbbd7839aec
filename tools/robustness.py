"""`build.py robustness`: numerical stability on stiff and extreme cases, over every
tree and mode, with figures. Each case traces seeded rays and counts failures against a
stated threshold; the table (JSON + Markdown) goes into the README, and
tests/test_robustness.py runs the same cases at a smaller size and asserts them.

Rows: {"case", "tree", "mode", "rays", "failures", "worst_error", "threshold", "metric"}.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import tandem_core  # noqa: E402
from tools.rays import offset_ray_origin  # noqa: E402
from tools.scenes import box, merge, point_lights, uv_sphere  # noqa: E402

# Every tree and packet mode; "wide" (the ISA's 8- or 16-ray packets) is the BVH's only.
TREES_MODES = [(tree, mode) for tree in ("bvh", "bsp") for mode in ("single", "simd", "bundle")] + [("bvh", "wide")]
# Relative t error allowed against the float64 oracle, in float32 ulps (2^-23 each) of
# the larger of t and the coordinates' magnitude (what the float inputs can resolve):
# the watertight test shears and subtracts coordinates, each step a few ulps.
T_ERROR_ULPS = 64
ULP = 2.0**-23


def _row(case, tree, mode, rays, failures, worst=None, threshold=None, metric=""):
    return {
        "case": case,
        "tree": tree,
        "mode": mode,
        "rays": int(rays),
        "failures": int(failures),
        "worst_error": None if worst is None else float(worst),
        "threshold": threshold,
        "metric": metric,
    }


def unit_vectors(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# ---------------------------------------------------------------------------- oracle


def brute_force_closest(vertices, indices, origins, directions, tmin=0.0, tmax=np.inf, chunk=256):
    """Closest hit of every ray over every triangle in float64 (Möller-Trumbore with
    closed edges): (t, prim), inf / -1 on a miss. The inputs are the float32 values the
    tracer sees, so any difference is the tracer's arithmetic."""
    tri = np.asarray(vertices, np.float64)[np.asarray(indices, np.int64)]
    p0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    o_all, d_all = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
    best_t = np.full(len(o_all), np.inf)
    best_prim = np.full(len(o_all), -1, np.int64)
    for start in range(0, len(o_all), chunk):
        o = o_all[start : start + chunk, None, :]
        d = d_all[start : start + chunk, None, :]
        p = np.cross(d, e2[None])
        det = np.einsum("rtk,tk->rt", p, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = o - p0[None]
            u = np.einsum("rtk,rtk->rt", s, p) * inv
            q = np.cross(s, e1[None])
            v = np.einsum("rtk,rtk->rt", np.broadcast_to(d, q.shape), q) * inv
            t = np.einsum("tk,rtk->rt", e2, q) * inv
            ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= tmin) & (t <= tmax)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        best_t[start : start + chunk] = t[np.arange(len(k)), k]
        best_prim[start : start + chunk] = np.where(np.isfinite(best_t[start : start + chunk]), k, -1)
    return best_t, best_prim


# Barycentric slack of the float64 re-test of the triangle a tracer reports: float64
# itself rounds, so a hit exactly on an edge (rays in a face plane reach walls at their
# edges) may come out a hair outside; within this it counts as on the edge.
EDGE_SLACK = 1e-9


def t_of_triangle(vertices, indices, prims, origins, directions, slack=EDGE_SLACK):
    """float64 t where each ray's line crosses its triangle `prims[k]` (edges widened by
    `slack`), else nan."""
    tri = np.asarray(vertices, np.float64)[np.asarray(indices, np.int64)[np.maximum(prims, 0)]]
    o, d = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - tri[:, 0]
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("ij,ij->i", d, q) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        inside = (det != 0) & (u >= -slack) & (v >= -slack) & (u + v <= 1 + slack) & (prims >= 0)
    return np.where(inside, t, np.nan)


def _gamma(n):
    u = 2.0**-24
    return n * u / (1 - n * u)


def t_error_bound(vertices, indices, prims, origins, directions):
    """The tracer's rounding-error bound of t (core/triangle.h, pbrt-v4's) for each ray
    against triangle `prims[k]`, evaluated in float64: a hit not above it is rejected as a
    possible self-intersection, so the oracle may not demand it."""
    tri = np.asarray(vertices, np.float64)[np.asarray(indices, np.int64)[np.maximum(prims, 0)]]
    o, d = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
    rows = np.arange(len(d))
    kz = np.argmax(np.abs(d), axis=1)
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    flip = d[rows, kz] < 0
    kx, ky = np.where(flip, ky, kx), np.where(flip, kx, ky)
    with np.errstate(divide="ignore", invalid="ignore"):
        sx, sy, sz = d[rows, kx] / d[rows, kz], d[rows, ky] / d[rows, kz], 1.0 / d[rows, kz]
        rel = tri - o[:, None, :]
        x = np.take_along_axis(rel, kx[:, None, None], 2)[..., 0]
        y = np.take_along_axis(rel, ky[:, None, None], 2)[..., 0]
        z = np.take_along_axis(rel, kz[:, None, None], 2)[..., 0]
        xs, ys, zs = x - sx[:, None] * z, y - sy[:, None] * z, sz[:, None] * z
        e = np.stack(
            [
                xs[:, 2] * ys[:, 1] - ys[:, 2] * xs[:, 1],
                xs[:, 0] * ys[:, 2] - ys[:, 0] * xs[:, 2],
                xs[:, 1] * ys[:, 0] - ys[:, 1] * xs[:, 0],
            ],
            1,
        )
        det = e.sum(axis=1)
        mx, my, mz, me = (np.abs(a).max(axis=1) for a in (xs, ys, zs, e))
        dz = _gamma(3) * mz
        dx, dy = _gamma(5) * (mx + mz), _gamma(5) * (my + mz)
        de = 2 * (_gamma(2) * mx * my + dy * mx + dx * my)
        return 3 * (_gamma(3) * me * mz + de * mz + dz * me) / np.abs(det)


def compare_to_oracle(hits, oracle_t, oracle_prim, scale, scene_arrays, rays):
    """Failures and the worst relative t error (against `scale`) of a tracer's closest
    hits, judged by float64: a miss is wrong if the oracle hits strictly inside some
    triangle (beyond the t error bound of a possible self-intersection); a hit is wrong if
    its triangle, re-tested in float64, is not crossed there (edges closed, within
    EDGE_SLACK), or if the oracle has a strictly closer hit. So a ray through a shared edge
    or onto coplanar duplicates may report either triangle."""
    t, prim = hits["t"].astype(np.float64), hits["prim"]
    hit, ref_hit = prim >= 0, oracle_prim >= 0
    tolerance = T_ERROR_ULPS * ULP
    t64 = t_of_triangle(*scene_arrays, prim, *rays)
    with np.errstate(invalid="ignore"):
        error = np.where(hit, np.abs(t - t64) / scale, 0.0)
        # A hit at t ~ 0 (an origin lying on, or within rounding of, a surface) is one the
        # tracer rejects as a possible self-intersection (t not above its error bound, with
        # a factor 2 for evaluating that bound in float64), so the oracle's may be skipped.
        bound = t_error_bound(*scene_arrays, oracle_prim, *rays)
        must_find = ref_hit & (oracle_t > np.maximum(tolerance * scale, 2 * bound))
        closer = hit & must_find & (oracle_t < t - tolerance * scale)
    error = np.where(np.isnan(error), np.inf, error)
    failures = (~hit & must_find) | (hit & (error > tolerance)) | closer
    finite = error[np.isfinite(error)]
    return int(failures.sum()), float(finite.max()) if finite.size else 0.0


# ---------------------------------------------------------------------------- cases


def case_watertight(rng, size):
    """Closed spheres (r = 2) at the origin and at 1e5: rays from inside must all hit,
    including rays aimed exactly at vertices and at the midpoints of shared edges."""
    rows = []
    for center in ((0.0, 0.0, 0.0), (1e5, 1e5, 1e5)):
        vertices, indices = uv_sphere(center, 2.0, 48, 96)
        c = np.asarray(center, np.float64)
        scene = tandem_core.Scene(vertices, indices)
        inside = c + unit_vectors(rng, size) * rng.uniform(0.0, 1.0, (size, 1))
        edges = np.concatenate([indices[:, [0, 1]], indices[:, [1, 2]], indices[:, [2, 0]]])
        midpoints = vertices[edges].astype(np.float64).mean(axis=1)[: size // 2]
        targets = np.concatenate([vertices.astype(np.float64), midpoints])
        origins = np.concatenate([inside, np.broadcast_to(c, targets.shape)]).astype(np.float32)
        directions = np.concatenate([unit_vectors(rng, size), targets - c]).astype(np.float32)
        for tree, mode in TREES_MODES:
            hits = scene.intersect(origins, directions, tree=tree, mode=mode)
            blocked = scene.occluded(origins, directions, tree=tree, mode=mode)
            escapes = int((hits["prim"] < 0).sum() + (~blocked).sum())
            rows.append(
                _row(f"watertight sphere at {center[0]:g}", tree, mode, 2 * len(origins), escapes, metric="escapes")
            )
    return rows


def scaled_room(scale, offset):
    vertices, indices = merge(
        [box((-5, -5, -5), (5, 5, 5)), uv_sphere((1.0, 0.5, -1.0), 1.5, 12, 24), box((-3, -3, -3), (-1, 0, 0))]
    )
    moved = vertices.astype(np.float64) * scale + np.asarray(offset) * scale
    return moved.astype(np.float32), indices


def case_scale_sweep(rng, size):
    """A room with objects scaled by 1e-5 ... 1e7, at the origin and 100 room sizes away:
    closest hits agree with the float64 brute-force oracle (same triangle or a tie, t
    within T_ERROR_ULPS ulps of the coordinates' magnitude)."""
    rows = []
    for scale in (1e-5, 1e-3, 1.0, 1e3, 1e5, 1e7):
        for offset in ((0.0, 0.0, 0.0), (1000.0, -700.0, 300.0)):
            vertices, indices = scaled_room(scale, offset)
            scene = tandem_core.Scene(vertices, indices)
            center = np.asarray(offset) * scale
            origins = (center + rng.uniform(-4, 4, (size, 3)) * scale).astype(np.float32)
            directions = unit_vectors(rng, size).astype(np.float32)
            ref_t, ref_prim = brute_force_closest(vertices, indices, origins, directions)
            magnitude = np.maximum(np.abs(ref_t), np.abs(origins.astype(np.float64)).max(axis=1))
            for tree, mode in TREES_MODES:
                hits = scene.intersect(origins, directions, tree=tree, mode=mode)
                failures, worst = compare_to_oracle(
                    hits, ref_t, ref_prim, magnitude, (vertices, indices), (origins, directions)
                )
                rows.append(
                    _row(
                        f"scale {scale:g}, offset {'100 sizes' if any(offset) else '0'}",
                        tree,
                        mode,
                        size,
                        failures,
                        worst,
                        T_ERROR_ULPS * ULP,
                        "rel. t error vs float64",
                    )
                )
    return rows


def case_self_intersection(rng, size):
    """Rays leaving random triangles at scales 1e-6 ... 1e6, from the hit point as the
    renderer computes it (float barycentric interpolation) offset by offset_ray_origin
    (Wächter & Binder 2019), into both hemispheres and at grazing angles, never hit their
    own triangle; neither do shadow segments toward points above the surface."""
    rows = []
    for scale in (1e-6, 1e-3, 1.0, 1e3, 1e6):
        count = 2000
        centers = rng.uniform(-100, 100, (count, 1, 3))
        corners = centers + rng.normal(scale=1.0, size=(count, 3, 3)) * rng.uniform(0.01, 3.0, (count, 1, 1))
        vertices = (corners * scale).reshape(-1, 3).astype(np.float32)
        indices = np.arange(3 * count, dtype=np.uint32).reshape(-1, 3)
        scene = tandem_core.Scene(vertices, indices)
        prim = rng.integers(0, count, size)
        tri = vertices[indices[prim]]
        uv = rng.random((size, 2)).astype(np.float32)
        flip = uv.sum(axis=1) > 1
        uv[flip] = 1 - uv[flip]
        u, v = uv[:, :1], uv[:, 1:]
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        points = (tri[:, 0] + e1 * u + e2 * v).astype(np.float32)  # float32, as the renderer
        normal = np.cross(e1.astype(np.float64), e2.astype(np.float64))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        side = np.where(rng.random((size, 1)) < 0.5, 1.0, -1.0)
        n = normal * side
        origins = offset_ray_origin(points, n)
        d = unit_vectors(rng, size)
        d = np.where((np.einsum("ij,ij->i", d, n) < 0)[:, None], d - 2 * np.einsum("ij,ij->i", d, n)[:, None] * n, d)
        grazing = rng.random(size) < 0.3
        tangent = d - np.einsum("ij,ij->i", d, n)[:, None] * n
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        d[grazing] = tangent[grazing] + 1e-3 * n[grazing]
        directions = d.astype(np.float32)
        light = (points + (n * rng.uniform(0.1, 10.0, (size, 1)) * scale)).astype(np.float32)
        to_light = (light.astype(np.float64) - origins).astype(np.float32)
        solo = tandem_core.Scene(tri.reshape(-1, 3), np.arange(3 * size, dtype=np.uint32).reshape(-1, 3))
        for tree, mode in TREES_MODES:
            hits = scene.intersect(origins, directions, tree=tree, mode=mode)
            own = int((hits["prim"] == prim).sum())
            # Each shadow ray against a scene of the source triangles only: any block is a self-hit.
            blocked = solo.occluded(origins, to_light, tmax=1.0, tree=tree, mode=mode)
            solo_hits = solo.intersect(origins, to_light, tmax=1.0, tree=tree, mode=mode)
            own_shadow = int((solo_hits["prim"] == np.arange(size)).sum())
            rows.append(
                _row(
                    f"self-intersection at scale {scale:g}", tree, mode, 2 * size, own + own_shadow, metric="self-hits"
                )
            )
            del blocked
    return rows


def special_rays(rng):
    """Rays with ±0 components, in box-face and split planes, and invalid ones."""
    faces = []
    for axis in range(3):
        for plane in (-5.0, 5.0, 0.0, -1.0):
            o = rng.uniform(-6, 6, (64, 3))
            o[:, axis] = plane
            d = rng.normal(size=(64, 3))
            d[:, axis] = rng.choice([0.0, -0.0], 64)
            faces.append((o, d))
    o = np.concatenate([f[0] for f in faces])
    d = np.concatenate([f[1] for f in faces])
    axis_rays = np.zeros((96, 3))
    axis_rays[np.arange(96), np.arange(96) % 3] = rng.choice([1.0, -1.0], 96)
    axis_rays[axis_rays == 0] = rng.choice([0.0, -0.0], (axis_rays == 0).sum())
    o = np.concatenate([o, rng.uniform(-4.9, 4.9, (96, 3))])
    d = np.concatenate([d, axis_rays])
    return o.astype(np.float32), d.astype(np.float32)


def case_special_rays(rng, size):
    """Signed-zero directions, rays lying in box faces and in the kd-tree's split planes
    (every axis-aligned face is one), against the float64 oracle; and invalid rays
    (zero, NaN and Inf directions or origins, tmin > tmax): a miss, never NaN."""
    del size
    rows = []
    vertices, indices = scaled_room(1.0, (0.0, 0.0, 0.0))
    scene = tandem_core.Scene(vertices, indices)
    origins, directions = special_rays(rng)
    ref_t, ref_prim = brute_force_closest(vertices, indices, origins, directions)
    magnitude = np.maximum(np.abs(ref_t), np.abs(origins.astype(np.float64)).max(axis=1))
    bad_o = np.array([[0, 0, 0], [np.nan, 0, 0], [0, np.inf, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]], np.float32)
    bad_d = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0], [np.nan, 1, 0], [-np.inf, 0, 0], [1, 0, 0]], np.float32)
    bad_tmin = np.array([0, 0, 0, 0, 0, 5], np.float32)
    bad_tmax = np.array([np.inf, np.inf, np.inf, np.inf, np.inf, 1], np.float32)
    # Invalid rays hidden among valid ones, so packets and bundles carry them as lanes.
    mixed_o = np.repeat(bad_o, 16, axis=0)
    mixed_d = np.repeat(bad_d, 16, axis=0)
    for tree, mode in TREES_MODES:
        hits = scene.intersect(origins, directions, tree=tree, mode=mode)
        failures, worst = compare_to_oracle(
            hits, ref_t, ref_prim, magnitude, (vertices, indices), (origins, directions)
        )
        rows.append(
            _row(
                "±0 directions, rays in face / split planes",
                tree,
                mode,
                len(origins),
                failures,
                worst,
                T_ERROR_ULPS * ULP,
                "rel. t error vs float64",
            )
        )
        inv = scene.intersect(
            mixed_o,
            mixed_d,
            tmin=np.repeat(bad_tmin, 16),
            tmax=np.repeat(bad_tmax, 16),
            tree=tree,
            mode=mode,
        )
        occ = scene.occluded(
            mixed_o, mixed_d, tmin=np.repeat(bad_tmin, 16), tmax=np.repeat(bad_tmax, 16), tree=tree, mode=mode
        )
        bad = int((inv["prim"] >= 0).sum() + np.isnan(inv["t"]).sum() + occ.sum())
        rows.append(
            _row("invalid rays (zero, NaN, Inf, tmin > tmax)", tree, mode, 2 * len(mixed_o), bad, metric="hits")
        )
        minus_zero = scene.intersect(origins[:64], directions[:64], tmin=-0.0, tree=tree, mode=mode)
        same = np.array_equal(minus_zero["prim"], hits["prim"][:64])
        rows.append(_row("tmin = -0, tmax = inf", tree, mode, 64, 0 if same else 64, metric="changed answers"))
    return rows


def case_invalid_lane_cost(rng, size):
    """Packets with an invalid lane (every 4th ray NaN) cost at most 2.5x per valid ray
    what all-valid packets cost."""
    from tools.rays import View, camera_rays

    vertices, indices = scaled_room(1.0, (0.0, 0.0, 0.0))
    scene = tandem_core.Scene(vertices, indices)
    side = max(64, int(math.sqrt(size * 16)) // 8 * 8)
    rays = camera_rays(View((4.0, -4.0, 3.0), (0.0, 0.0, -1.0), (0, 0, 1)), side, side)
    poisoned = rays.directions.copy()
    poisoned[3::4] = np.nan
    rows = []
    for tree, mode in TREES_MODES:
        # Clean and poisoned rays in alternation, each timed by the calling thread's CPU
        # time (one-thread traces run on it): a busy machine then slows both alike, where
        # wall time, one set after the other, once let a burst of load fall on one of them.
        best = {"clean": math.inf, "mixed": math.inf}
        for _ in range(5):
            for key, dirs in (("clean", rays.directions), ("mixed", poisoned)):
                t0 = time.thread_time()
                scene.intersect(rays.origins, dirs, tree=tree, mode=mode, threads=1)
                best[key] = min(best[key], time.thread_time() - t0)
        clean = best["clean"] / rays.count
        mixed = best["mixed"] / (rays.count * 0.75)
        ratio = mixed / clean
        rows.append(
            _row(
                "invalid lanes: time per valid ray",
                tree,
                mode,
                rays.count,
                int(ratio > 2.5),
                ratio,
                2.5,
                "slowdown",
            )
        )
    return rows


DEGENERATE_TRIANGLES = 3000  # of each kind


def case_degenerate_triangles(rng, size):
    """Zero-area, collinear and repeated-vertex triangles among real ones: rays aimed at
    them never hit them and no result is NaN."""
    good_v, good_i = box((-1, -1, -1), (1, 1, 1))
    # The needles' boxes overlap, so tracing cost grows with their number squared: their
    # count is capped and the rays are many aimed at them.
    p = rng.uniform(-0.5, 0.5, (min(size, DEGENERATE_TRIANGLES), 3))
    degenerate = np.stack([p, p, p + 1e-3], axis=1)  # repeated vertex
    collinear = np.stack([p, p + 0.1, p + 0.2], axis=1)
    points = np.stack([p, p, p], axis=1)
    dv = np.concatenate([degenerate, collinear, points]).reshape(-1, 3).astype(np.float32)
    di = np.arange(len(dv), dtype=np.uint32).reshape(-1, 3) + len(good_v)
    vertices = np.concatenate([good_v, dv])
    indices = np.concatenate([good_i, di])
    scene = tandem_core.Scene(vertices, indices)
    targets = dv.reshape(-1, 3, 3).mean(axis=1)[rng.integers(0, len(dv) // 3, size)]
    origins = np.full_like(targets, 0.9) + rng.normal(scale=0.01, size=targets.shape).astype(np.float32)
    directions = (targets - origins).astype(np.float32)
    rows = []
    for tree, mode in TREES_MODES:
        hits = scene.intersect(origins, directions, tmax=np.ones(len(origins), np.float32) * 1.01, tree=tree, mode=mode)
        bad = int((hits["prim"] >= len(good_i)).sum() + np.isnan(hits["t"]).sum() + np.isnan(hits["u"]).sum())
        rows.append(_row("degenerate triangles", tree, mode, len(origins), bad, metric="hits on degenerates, NaN"))
    return rows


def case_stiff_builds(rng, size):
    """Inputs that defeat naive kd-tree builders (tools/stiff.py), at 1e5 triangles where
    the kind allows: the BSP build stays within its bounds (depth <= round(8 + 1.3 log2 N),
    tri_refs <= 8 N + 64) and its time is reported; rays aimed at the triangles get the
    BVH's answers in every BSP mode."""
    from tools.stiff import stiff_meshes

    rows = []
    for name, (vertices, indices) in stiff_meshes(rng, count=size).items():
        scene = tandem_core.Scene(vertices, indices)
        t0 = time.perf_counter()
        stats = scene.tree_stats("bsp")
        seconds = time.perf_counter() - t0
        n = len(indices)
        depth_limit = round(8 + 1.3 * math.log2(n))
        over = int(stats["max_depth"] > depth_limit) + int(stats["tri_refs"] > 8 * n + 64)
        rows.append(
            _row(
                f"BSP build: {name} ({n:,} triangles)",
                "bsp",
                "build",
                n,
                over,
                seconds,
                None,
                f"seconds; depth {stats['max_depth']}/{depth_limit}, refs {stats['tri_refs'] / n:.2f} N",
            )
        )
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        count = 2000
        origins = rng.uniform(lo - 1, hi + 1, (count, 3)).astype(np.float32)
        targets = vertices[indices[rng.integers(0, n, count)]].astype(np.float64).mean(axis=1)
        directions = (targets - origins).astype(np.float32)
        reference = scene.intersect(origins, directions, tree="bvh", mode="single")
        for mode in ("single", "simd", "bundle"):
            hits = scene.intersect(origins, directions, tree="bsp", mode=mode)
            differ = int((hits["prim"] != reference["prim"]).sum() + (hits["t"] != reference["t"]).sum())
            rows.append(_row(f"BSP answers: {name}", "bsp", mode, count, differ, metric="differences from BVH"))
    return rows


def _render(vertices, indices, camera, **kwargs):
    job = tandem_core.RenderJob(
        tandem_core.Scene(vertices, indices),
        width=kwargs.pop("width", 32),
        height=kwargs.pop("height", 32),
        camera=camera,
        triangle_material=np.zeros(len(indices), np.uint32),
        **kwargs,
    )
    job.start()
    tiles = []
    while True:
        got = job.wait_tiles(0.05)
        tiles += got
        if job.stats()["finished"] and not got:
            break
    job.join()
    return [t[4] for t in tiles], job.stats()


def _camera(position, target, clip_start=0.01, clip_end=1000.0):
    position = np.asarray(position, np.float64)
    back = position - np.asarray(target, np.float64)
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 0 else np.array([1.0, 0.0, 0.0])
    up = np.cross(back, right)
    return {
        "position": position.astype(np.float32),
        "right": right.astype(np.float32),
        "up": up.astype(np.float32),
        "back": back.astype(np.float32),
        "window": np.array([-0.6, 0.6, -0.6, 0.6], np.float32),
        "clip_start": clip_start,
        "clip_end": clip_end,
    }


def case_shading_extremes(rng, size):
    """Glass of IOR 1.0 and 3.0 (total internal reflection inside), emission of 1e6, a
    light inside an object, the camera inside an object, clip start 1e-6 and clip end
    1e9, with AO, GI and 8 levels of reflection: every pixel finite, in every strategy."""
    del rng, size
    sphere_v, sphere_i = uv_sphere((0.0, 0.0, 1.0), 1.0, 24, 48)
    floor_v, floor_i = box((-5, -5, -0.1), (5, 5, 0))
    vertices, indices = merge([(sphere_v, sphere_i), (floor_v, floor_i)])
    outside = _camera((0.0, -4.0, 2.0), (0.0, 0.0, 1.0))
    light = {"lights": point_lights([[2.0, -2.0, 4.0]], np.full((1, 3), 50.0, np.float32))}
    world = {"world_color": np.array([0.3, 0.3, 0.3], np.float32)}
    paths = {"max_depth": 8, "ao_samples": 2, "ao_distance": 2.0, "gi_bounces": 2, "samples": 2}

    def material(**fields):
        m = {"base_colors": np.array([[0.8, 0.8, 0.8]], np.float32)}
        m.update({k: np.array([v], np.float32) for k, v in fields.items()})
        return m

    cases = {
        "glass IOR 1.0": (outside, material(transmission=1.0, ior=1.0), light),
        "glass IOR 3.0, TIR inside": (outside, material(transmission=1.0, ior=3.0), light),
        "camera inside glass (TIR)": (
            _camera((0.0, 0.0, 1.0), (0.3, 0.4, 1.2)),
            material(transmission=1.0, ior=3.0),
            light,
        ),
        "emission 1e6": (outside, material(emission=np.full(3, 1e6, np.float32)), light),
        "light inside an object": (
            outside,
            material(),
            {"lights": point_lights([[0, 0, 1]], np.full((1, 3), 50.0, np.float32))},
        ),
        "camera inside an object": (_camera((0.0, 0.0, 1.0), (1.0, 0.0, 1.0)), material(), light),
        "clip start 1e-6, clip end 1e9": (_camera((0.0, -4.0, 2.0), (0.0, 0.0, 1.0), 1e-6, 1e9), material(), light),
        "light of 1e9 W/sr": (
            outside,
            material(),
            {"lights": point_lights([[2.0, -2.0, 4.0]], np.full((1, 3), 1e9, np.float32))},
        ),
    }
    rows = []
    for name, (camera, mat, lights) in cases.items():
        if "emission" in mat:
            mat["emission"] = mat["emission"].reshape(1, 3)
        for strategy in ("coupled", "bvh", "bsp"):
            tiles, stats = _render(vertices, indices, camera, **mat, **lights, **world, **paths, strategy=strategy)
            values = np.concatenate([t.reshape(-1) for t in tiles]) if tiles else np.zeros(0)
            bad = int((~np.isfinite(values)).sum()) + (0 if stats["error"] == "" and tiles else 1)
            rows.append(_row(f"shading: {name}", strategy, "render", values.size // 4, bad, metric="non-finite values"))
    return rows


CASES = {
    "watertight": case_watertight,
    "scale": case_scale_sweep,
    "self_intersection": case_self_intersection,
    "special_rays": case_special_rays,
    "invalid_lane_cost": case_invalid_lane_cost,
    "degenerate": case_degenerate_triangles,
    "stiff_builds": case_stiff_builds,
    "shading": case_shading_extremes,
}
# Rays per case for the report; the tests use SIZE_QUICK.
SIZE_FULL = 100_000
SIZE_QUICK = 2000


def run_cases(names, size, seed=20261213):
    rows = []
    for name in names:
        rng = np.random.default_rng([seed, list(CASES).index(name)])
        t0 = time.perf_counter()
        rows += CASES[name](rng, size)
        print(f"[robustness] {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return rows


def markdown(rows):
    lines = [
        "| case | tree | mode | rays | failures | worst error | threshold | metric |",
        "|---|---|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        worst = "" if r["worst_error"] is None else f"{r['worst_error']:.3g}"
        threshold = "" if r["threshold"] is None else f"{r['threshold']:.3g}"
        lines.append(
            f"| {r['case']} | {r['tree']} | {r['mode']} | {r['rays']:,} | {r['failures']} | {worst} | {threshold} "
            f"| {r['metric']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(prog="build.py robustness", description=__doc__)
    parser.add_argument("--case", action="append", choices=list(CASES), help="repeatable (default: all)")
    parser.add_argument("--size", type=int, default=None, help=f"rays per case (default {SIZE_FULL:,})")
    parser.add_argument("--quick", action="store_true", help=f"{SIZE_QUICK:,} rays per case")
    parser.add_argument("--json", default=str(ROOT / "results" / "robustness.json"))
    args = parser.parse_args(argv)
    size = args.size or (SIZE_QUICK if args.quick else SIZE_FULL)
    rows = run_cases(args.case or list(CASES), size)
    output = Path(args.json)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(rows, indent=1) + "\n")
    table = markdown(rows)
    output.with_suffix(".md").write_text(table)
    print(table)
    failed = [r for r in rows if r["failures"]]
    print(f"{len(rows)} rows, {len(failed)} with failures; wrote {output} and {output.with_suffix('.md')}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
