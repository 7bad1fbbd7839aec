"""The SAH kd-tree ("BSP"): every mode returns the answers of the BVH's single rays, it
agrees with Embree, and stiff inputs build within the depth and reference bounds."""

import math
import time

import numpy as np
import pytest
from meshes import grid, room_with_objects, sphere, triangle_soup
from oracle import Embree, assert_same_answers, compare_hits

import tandem_core
from tools.rays import View, camera_rays
from tools.stiff import stiff_meshes

MODES = ("single", "simd", "bundle")


def assert_bsp_matches_bvh(scene, origins, directions, tmin=0.0, tmax=np.inf):
    return assert_same_answers(scene, [("bsp", m) for m in MODES], origins, directions, tmin, tmax)


def test_camera_rays_in_a_room():
    vertices, indices = room_with_objects()
    scene = tandem_core.Scene(vertices, indices)
    rays = camera_rays(View((4.0, -4.0, 3.0), (0.0, 0.0, -1.0), (0, 0, 1)), 96, 64)
    hits = assert_bsp_matches_bvh(scene, rays.origins, rays.directions)
    assert (hits["prim"] >= 0).all()


def test_random_rays_through_a_triangle_soup(rng):
    vertices, indices = triangle_soup(rng, count=3000)
    scene = tandem_core.Scene(vertices, indices)
    origins = rng.uniform(-12, 12, (20000, 3)).astype(np.float32)
    directions = rng.normal(size=(20000, 3)).astype(np.float32)
    tmax = rng.uniform(0.5, 30.0, 20000).astype(np.float32)
    assert_bsp_matches_bvh(scene, origins, directions, tmax=tmax)
    oracle = Embree(vertices, indices)
    compare_hits(
        scene.intersect(origins, directions, tree="bsp"),
        oracle.intersect(origins, directions),
        (vertices, indices),
        (origins, directions),
    )


def test_rays_in_split_planes_and_on_node_boundaries(rng):
    # A grid of unit cells: the kd-tree splits on the cell planes x, y = k * 0.25 and z = 0.
    vertices, indices = grid(16, size=2.0)
    boxes = [grid(4, size=0.5, z=z) for z in (0.5, 1.0)]
    for v, f in boxes:
        indices = np.concatenate([indices, f + len(vertices)])
        vertices = np.concatenate([vertices, v])
    scene = tandem_core.Scene(vertices, indices)
    n = 6000
    planes = np.round(rng.uniform(-2, 2, (n, 3)) * 4) / 4  # coordinates exactly on split planes
    origins = np.column_stack([planes[:, 0], planes[:, 1], rng.choice([-1.0, 0.5, 0.75, 2.0], n)])
    directions = np.zeros((n, 3))
    axis = rng.integers(0, 3, n)
    directions[np.arange(n), axis] = rng.choice([-1.0, 1.0], n)
    oblique = rng.random(n) < 0.3
    directions[oblique] = rng.normal(size=(oblique.sum(), 3))
    directions = np.where(directions == 0, rng.choice([0.0, -0.0], (n, 3)), directions)
    hits = assert_bsp_matches_bvh(scene, origins.astype(np.float32), directions.astype(np.float32))
    assert (hits["prim"] >= 0).mean() > 0.2


def test_partial_groups_and_invalid_lanes(rng):
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    origins = rng.uniform(-3, 3, (1037, 3)).astype(np.float32)
    directions = rng.normal(size=(1037, 3)).astype(np.float32)
    origins[::97, 1] = np.nan
    directions[5::101] = 0.0
    assert_bsp_matches_bvh(scene, origins, directions)


@pytest.mark.parametrize("name", ["coincident", "fan", "slivers", "coplanar_grid", "far_outlier", "zero_area"])
def test_stiff_inputs_build_within_bounds(name, rng):
    vertices, indices = stiff_meshes(rng)[name]  # 20K-triangle versions (tools/stiff.py)
    scene = tandem_core.Scene(vertices, indices)
    t0 = time.perf_counter()
    stats = scene.tree_stats("bsp")
    seconds = time.perf_counter() - t0
    n = len(indices)
    assert seconds < 10.0, f"{name}: build took {seconds:.1f} s"
    assert stats["max_depth"] <= math.ceil(8 + 1.3 * math.log2(n))
    assert stats["tri_refs"] <= 8 * n + 64
    # and it still answers like the BVH
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    origins = rng.uniform(lo - 1, hi + 1, (3000, 3)).astype(np.float32)
    targets = vertices[indices[rng.integers(0, n, 3000)]].mean(axis=1)
    assert_bsp_matches_bvh(scene, origins, (targets - origins).astype(np.float32))


def test_tree_stats_describe_the_bsp():
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    assert not scene.is_built("bsp")
    stats = scene.tree_stats("bsp")
    assert scene.is_built("bsp") and stats["tree"] == "bsp"
    assert stats["tri_refs"] >= len(indices) and stats["nodes"] == 2 * stats["leaves"] - 1
    assert stats["bytes"] >= 8 * stats["nodes"] + 4 * stats["tri_refs"]
    # Over non-empty leaves; the paper's trees average under 3, and so does this one.
    assert 1 <= stats["mean_tris_per_leaf"] < 3


def test_the_bsp_is_the_same_for_any_build_thread_count(rng):
    """Subtrees below the serial top are built in parallel and appended in a fixed order:
    1, 2 and 3 threads give the same tree (stats) and the same answers, bit for bit."""
    vertices, indices = triangle_soup(rng, count=60000, extent=40.0, size=1.5)
    origins = rng.uniform(-45, 45, (4000, 3)).astype(np.float32)
    directions = rng.normal(size=(4000, 3)).astype(np.float32)
    results = []
    for threads in (1, 2, 3):
        scene = tandem_core.Scene(vertices, indices, build_threads=threads)
        stats = scene.tree_stats("bsp")
        assert stats["build_threads"] == threads and stats["parallel_subtrees"] > 8
        hits = scene.intersect(origins, directions, tree="bsp", mode="single")
        shape = {k: v for k, v in stats.items() if k not in ("seconds", "build_threads")}
        results.append((shape, hits["prim"], hits["t"].view(np.uint32)))
    for shape, prim, t in results[1:]:
        assert shape == results[0][0]
        assert np.array_equal(prim, results[0][1]) and np.array_equal(t, results[0][2])
    assert_bsp_matches_bvh(scene, origins, directions)


def test_building_the_bsp_does_not_build_the_bvh():
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    scene.intersect(np.zeros((4, 3)), np.ones((4, 3)), tree="bsp")
    assert scene.is_built("bsp") and not scene.is_built("bvh")


@pytest.mark.parametrize("name", ["bunny", "conference"])
def test_shared_scenes_bsp_matches_bvh_and_embree(name, shared_scene):
    from tools.rays import ao_rays, shadow_rays, surface_hits

    spec, mesh = shared_scene(name)
    scene = tandem_core.Scene(mesh.vertices, mesh.indices)
    # Leaves as small as the paper's, within the reference and depth bounds.
    stats = scene.tree_stats("bsp")
    n = len(mesh.indices)
    assert stats["mean_tris_per_leaf"] < 3
    assert stats["tri_refs"] <= 8 * n + 64
    assert stats["max_depth"] <= math.ceil(8 + 1.3 * math.log2(n))
    primary = camera_rays(spec.view, 192, 192)
    hits = assert_bsp_matches_bvh(scene, primary.origins, primary.directions)
    oracle = Embree(mesh.vertices, mesh.indices)
    strict, _ = compare_hits(
        hits,
        oracle.intersect(primary.origins, primary.directions),
        (mesh.vertices, mesh.indices),
        (primary.origins, primary.directions),
    )
    assert strict >= 0.9999
    surface = surface_hits(mesh.vertices, mesh.indices, primary, hits)
    diagonal = float(np.linalg.norm(mesh.vertices.max(0) - mesh.vertices.min(0)))
    for rays in (shadow_rays(surface, spec.light), ao_rays(surface, 0.1 * diagonal)):
        assert_bsp_matches_bvh(scene, rays.origins, rays.directions, tmax=rays.tmax)
