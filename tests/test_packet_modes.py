"""SIMD packets (mode="simd"), 8x8 bundles (mode="bundle") and the ISA's wide packets
(mode="wide": 16 rays with AVX-512, 8 with AVX2) return exactly the answers of single
rays, for coherent and incoherent rays alike, closest-hit and any-hit."""

import numpy as np
import pytest
from meshes import grid, room_with_objects, sphere, triangle_soup
from oracle import assert_same_answers

import tandem_core
from tools.rays import (
    RaySet,
    SurfaceHits,
    View,
    ao_rays_per_point,
    camera_rays,
    packets_in_random_order,
    tile_order_pixels,
)

MODES = ("simd", "bundle", "wide")


def assert_modes_match(scene, origins, directions, tmin=0.0, tmax=np.inf):
    return assert_same_answers(scene, [("bvh", m) for m in MODES], origins, directions, tmin, tmax)


def room_scene():
    vertices, indices = room_with_objects()
    return tandem_core.Scene(vertices, indices), vertices, indices


@pytest.mark.parametrize("tile", [4, 8, 16])
def test_camera_rays_come_in_square_blocks_of_4_16_and_64(tile):
    """Every pixel once, and each group of 4, 16 (the AVX-512 packet) and 64 consecutive
    rays of a full tile is a square pixel block, as the renderer emits them."""
    x, y = tile_order_pixels(64, 48, tile)
    assert len(x) == 64 * 48 and len(set(zip(x.tolist(), y.tolist(), strict=True))) == 64 * 48
    for group, side in ((4, 2), (16, 4), (64, 8)):
        if group > tile * tile:
            continue
        gx, gy = x.reshape(-1, group), y.reshape(-1, group)
        assert (gx.max(1) - gx.min(1) == side - 1).all() and (gy.max(1) - gy.min(1) == side - 1).all()
        assert (gx.min(1) % side == 0).all() and (gy.min(1) % side == 0).all()


def test_packets_in_random_order_keep_each_packet_whole():
    """The benchmark's shuffled AO diagnostic: the same rays, each packet's 4 together and
    in order, the packets permuted, a partial last packet left last."""
    count = 4 * 50 + 3
    ids = np.arange(count, dtype=np.float32)
    rays = RaySet(np.column_stack([ids, ids, ids]), np.ones((count, 3), np.float32), ids.copy(), "occluded")
    shuffled = packets_in_random_order(rays)
    order = shuffled.tmax.astype(int)
    assert sorted(order.tolist()) == list(range(count)) and order.tolist() != list(range(count))
    packets = order[:200].reshape(-1, 4)
    assert (packets % 4 == np.arange(4)).all() and (np.diff(packets, axis=1) == 1).all()
    assert order[200:].tolist() == [200, 201, 202]
    assert np.array_equal(shuffled.origins[:, 0], shuffled.tmax)


def test_ao_rays_per_point_pack_neighbouring_strata_of_one_point():
    """The paper's AO workload in the benchmark: side^2 rays from every side^2-th hit, each
    2x2 packet from one origin with its 4 samples in one 2x2 block of strata, one sample in
    every stratum of a point."""
    rng = np.random.default_rng(1)
    side, hits = 6, 3 * 36 + 5
    normals = rng.normal(size=(hits, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    surface = SurfaceHits(rng.random((hits, 3)) * 10, normals, np.ones(hits, bool), -normals)
    rays = ao_rays_per_point(surface, 2.5, side=side)
    per_point = side * side
    assert rays.count == 4 * per_point and rays.query == "occluded" and (rays.tmax == 2.5).all()
    points = np.repeat(np.arange(0, hits, per_point), per_point)
    normal = normals[points]
    d = rays.directions.astype(np.float64)
    assert np.allclose(np.linalg.norm(d, axis=1), 1, atol=1e-6)
    cos = np.einsum("ij,ij->i", d, normal)
    assert (cos > 0).all()
    packet_origins = rays.origins.reshape(-1, 4, 3)
    assert (packet_origins == packet_origins[:, :1]).all()
    assert (rays.origins.reshape(4, per_point, 3) == rays.origins.reshape(4, per_point, 3)[:, :1]).all()
    # r1 = 1 - cos^2 (the sample's first coordinate): a packet's four lie in two adjacent
    # strata of width 1/side, and a point's 36 fill every stratum of r1 equally.
    r1 = 1 - cos**2
    stratum = np.floor(np.clip(r1, 0, 1 - 1e-9) * side).astype(int)
    packets = stratum.reshape(-1, 4)
    assert (packets.max(1) - packets.min(1) <= 1).all() and (packets.min(1) % 2 == 0).all()
    for point in stratum.reshape(4, per_point):
        assert np.bincount(point, minlength=side).tolist() == [side] * side
    with pytest.raises(ValueError, match="even"):
        ao_rays_per_point(surface, 2.5, side=5)


def test_coherent_camera_tiles():
    scene, _, _ = room_scene()
    rays = camera_rays(View((4.0, -4.0, 3.0), (0.0, 0.0, -1.0), (0, 0, 1)), 96, 64)
    hits = assert_modes_match(scene, rays.origins, rays.directions)
    assert (hits["prim"] >= 0).all()


@pytest.mark.parametrize("tree", ["bvh", "bsp"])
@pytest.mark.parametrize("side", [4, 16])
def test_every_bundle_size_returns_the_single_ray_answers(tree, side, rng):
    """4x4 and 16x16 bundles (the packet sizes of the paper's Fig. 4), on camera tiles of
    their own size and on random rays, closest-hit and any-hit."""
    scene, _, _ = room_scene()
    rays = camera_rays(View((4.0, -4.0, 3.0), (0.0, 0.0, -1.0), (0, 0, 1)), 96, 64, tile=side)
    origins = np.concatenate([rays.origins, rng.uniform(-6, 6, (3000, 3)).astype(np.float32)])
    directions = np.concatenate([rays.directions, rng.normal(size=(3000, 3)).astype(np.float32)])
    reference = scene.intersect(origins, directions, tree="bvh", mode="single")
    hits = scene.intersect(origins, directions, tree=tree, mode="bundle", bundle_size=side)
    assert scene.last_stats()["bundle_size"] == side and scene.last_stats()["bundles"] > 0
    np.testing.assert_array_equal(hits["prim"], reference["prim"])
    np.testing.assert_array_equal(hits["t"], reference["t"])
    tmax = np.where(reference["prim"] >= 0, reference["t"] * 0.999, 5.0).astype(np.float32)
    expected = scene.occluded(origins, directions, tmax=tmax, tree="bvh", mode="single")
    np.testing.assert_array_equal(
        scene.occluded(origins, directions, tmax=tmax, tree=tree, mode="bundle", bundle_size=side), expected
    )


def test_bundle_size_must_be_4_8_or_16():
    scene, _, _ = room_scene()
    for side in (0, 2, 5, 32):
        with pytest.raises(ValueError, match="bundle_size must be 4, 8 or 16"):
            scene.intersect(np.zeros((4, 3), np.float32), np.ones((4, 3), np.float32), mode="bundle", bundle_size=side)


def test_random_rays(rng):
    vertices, indices = triangle_soup(rng, count=2000)
    scene = tandem_core.Scene(vertices, indices)
    origins = rng.uniform(-12, 12, (20000, 3)).astype(np.float32)
    directions = rng.normal(size=(20000, 3)).astype(np.float32)
    tmax = rng.uniform(0.5, 30.0, 20000).astype(np.float32)
    assert_modes_match(scene, origins, directions, tmax=tmax)


def test_axis_aligned_rays_with_signed_zero_components(rng):
    vertices, indices = grid(32, size=4.0)
    scene = tandem_core.Scene(vertices, indices)
    n = 4096
    origins = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.choice([-2.0, 0.0, 2.0], n)])
    # Grid lines lie at multiples of 0.25: put some origins exactly on them and on the plane.
    origins[: n // 4, 0] = np.round(origins[: n // 4, 0] * 4) / 4
    axis = rng.integers(0, 3, n)
    directions = np.zeros((n, 3))
    directions[np.arange(n), axis] = rng.choice([-1.0, 1.0], n)
    zeros = rng.choice([0.0, -0.0], (n, 3))
    directions = np.where(directions == 0, zeros, directions)
    hits = assert_modes_match(scene, origins.astype(np.float32), directions.astype(np.float32))
    assert (hits["prim"] >= 0).any()


def test_rays_through_shared_edges_and_vertices(rng):
    vertices, indices = grid(16, size=2.0)
    scene = tandem_core.Scene(vertices, indices)
    # Targets: every vertex and every edge midpoint of the grid, from random origins above.
    edges = np.concatenate([indices[:, [0, 1]], indices[:, [1, 2]], indices[:, [2, 0]]])
    targets = np.concatenate([vertices, (vertices[edges[:, 0]] + vertices[edges[:, 1]]) / 2])
    origins = targets + np.column_stack(
        [rng.uniform(-1, 1, len(targets)), rng.uniform(-1, 1, len(targets)), rng.uniform(0.5, 3, len(targets))]
    )
    directions = targets - origins
    hits = assert_modes_match(scene, origins.astype(np.float32), directions.astype(np.float32))
    inside = (np.abs(targets[:, 0]) < 2 - 1e-3) & (np.abs(targets[:, 1]) < 2 - 1e-3)
    assert (hits["prim"][inside] >= 0).all(), "rays aimed at interior edges and vertices must hit (watertight)"


@pytest.mark.parametrize("count", [1, 3, 5, 63, 65, 1000 + 37])
def test_partial_last_groups(count, rng):
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    origins = rng.uniform(-3, 3, (count, 3)).astype(np.float32)
    directions = rng.normal(size=(count, 3)).astype(np.float32)
    assert_modes_match(scene, origins, directions)


def test_inactive_lanes_inside_groups(rng):
    scene, _, _ = room_scene()
    rays = camera_rays(View((4.0, -4.0, 3.0), (0.0, 0.0, -1.0), (0, 0, 1)), 32, 32)
    origins, directions = rays.origins.copy(), rays.directions.copy()
    n = len(origins)
    tmin = np.zeros(n, np.float32)
    tmax = np.full(n, np.inf, np.float32)
    pick = rng.choice(n, 200, replace=False)
    origins[pick[:50], 0] = np.nan
    directions[pick[50:100]] = 0.0
    tmin[pick[100:150]] = 5.0
    tmax[pick[100:150]] = 1.0  # tmin > tmax
    directions[pick[150:200], 2] = np.inf
    hits = assert_modes_match(scene, origins, directions, tmin=tmin, tmax=tmax)
    assert (hits["prim"][pick] == -1).all()


def test_shadow_bundles_from_different_origins_toward_a_light(rng):
    scene, _, _ = room_scene()
    rays = camera_rays(View((4.0, -4.0, 3.0), (0.0, 0.0, -1.0), (0, 0, 1)), 64, 64)
    hits = scene.intersect(rays.origins, rays.directions)
    points = rays.origins + rays.directions * hits["t"][:, None] * 0.999
    light = np.array([0.5, 0.5, 4.0], np.float32)
    assert_modes_match(scene, points.astype(np.float32), (light - points).astype(np.float32), tmax=1.0)


def test_the_shadow_cache_never_changes_an_answer(rng):
    """The BVH's any-hit packets first test the triangle that last blocked a lane of the
    thread's previous packet. Packets alternate between rays that the wall blocks (the
    wall enters the cache) and rays the cached wall must not block: ending just short of
    it, passing beside its edges, starting behind it, or leaving everything; every tree's
    packets and bundles give the single-ray answers."""
    wall = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    floor = np.array([[-4, -4, -3], [4, -4, -3], [4, 4, -3], [-4, 4, -3]], np.float32)
    vertices = np.concatenate([wall, floor])
    indices = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]], np.int32)
    scene = tandem_core.Scene(vertices, indices)
    n = 4096
    xy = rng.uniform(-0.9, 0.9, (n, 2)).astype(np.float32)
    origins = np.column_stack([xy, np.full(n, 2.0, np.float32)])
    directions = np.tile(np.array([0.0, 0.0, -1.0], np.float32), (n, 1))
    tmax = np.full(n, 10.0, np.float32)
    kind = (np.arange(n) // 16) % 5  # whole 16-ray packets of one kind, in turn
    tmax[kind == 1] = np.nextafter(np.float32(2.0), np.float32(0.0))  # ends just short of the wall
    beside = kind == 2  # just beyond the wall's edges, onto the floor
    origins[beside, 0] = np.where(xy[beside, 0] > 0, 1.0, -1.0) * rng.uniform(1.0001, 1.5, beside.sum())
    origins[kind == 3, 2] = -0.5  # behind the wall, toward the floor
    directions[kind == 4] = -directions[kind == 4]  # away from everything
    candidates = [(tree, mode) for tree in ("bvh", "bsp") for mode in MODES if (tree, mode) != ("bsp", "wide")]
    hits = assert_same_answers(scene, candidates, origins, directions, tmax=tmax)
    occluded = scene.occluded(origins, directions, tmax=tmax)
    assert occluded[kind == 0].all() and not occluded[kind == 1].any() and not occluded[kind == 4].any()
    assert occluded[kind == 2].all() and occluded[kind == 3].all()
    assert (hits["prim"][kind == 2] >= 2).all() and (hits["prim"][kind == 3] >= 2).all()


def test_bundles_cut_box_tests_and_report_fallbacks(rng):
    scene, _, _ = room_scene()
    rays = camera_rays(View((4.0, -4.0, 3.0), (0.0, 0.0, -1.0), (0, 0, 1)), 128, 128)
    per_ray = {}
    for mode in ("single", "simd", "bundle"):
        scene.intersect(rays.origins, rays.directions, mode=mode)
        stats = scene.last_stats()
        per_ray[mode] = stats["box_tests_per_ray"]
        if mode == "bundle":
            assert stats["bundles"] == 128 * 128 // 64
            assert stats["bundle_fallbacks"] < stats["bundles"] // 10
            assert stats["frustum_tests"] > 0
    assert per_ray["simd"] < per_ray["single"] / 2 and per_ray["bundle"] < per_ray["single"] / 8

    # Incoherent (hemisphere) rays have mixed direction signs: bundles fall back to packets.
    origins = np.zeros((4096, 3), np.float32)
    directions = rng.normal(size=(4096, 3)).astype(np.float32)
    scene.occluded(origins, directions, tmax=2.0, mode="bundle")
    stats = scene.last_stats()
    assert stats["bundle_fallbacks"] == stats["bundles"] == 64


def test_threads_do_not_change_packet_answers(rng):
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    origins = rng.uniform(-3, 3, (30000, 3)).astype(np.float32)
    directions = rng.normal(size=(30000, 3)).astype(np.float32)
    for mode in MODES:
        one = scene.intersect(origins, directions, mode=mode, threads=1)
        many = scene.intersect(origins, directions, mode=mode, threads=0)
        assert np.array_equal(one["prim"], many["prim"]) and np.array_equal(one["t"], many["t"])


@pytest.mark.parametrize("name", ["bunny", "conference"])
def test_shared_scenes_all_modes_match(name, shared_scene, rng):
    from tools.rays import ao_rays, shadow_rays, surface_hits

    spec, mesh = shared_scene(name)
    scene = tandem_core.Scene(mesh.vertices, mesh.indices)
    primary = camera_rays(spec.view, 192, 192)
    hits = assert_modes_match(scene, primary.origins, primary.directions)
    surface = surface_hits(mesh.vertices, mesh.indices, primary, hits)
    diagonal = float(np.linalg.norm(mesh.vertices.max(0) - mesh.vertices.min(0)))
    for rays in (shadow_rays(surface, spec.light), ao_rays(surface, 0.1 * diagonal)):
        assert_modes_match(scene, rays.origins, rays.directions, tmax=rays.tmax)
