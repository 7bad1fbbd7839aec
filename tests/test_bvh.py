"""BVH construction: lazy, bounded on stiff input, and reported in tree_stats."""

import time

import numpy as np
import pytest
from meshes import grid, sphere, triangle_soup

import tandem_core


def test_bvh_is_built_lazily_on_first_query():
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    assert not scene.is_built("bvh")
    scene.intersect(np.zeros((1, 3)), np.ones((1, 3)))
    assert scene.is_built("bvh")


def test_tree_stats_describe_the_tree():
    vertices, indices = grid(64)
    scene = tandem_core.Scene(vertices, indices)
    stats = scene.tree_stats("bvh")
    triangles = len(indices)
    assert stats["tree"] == "bvh"
    assert stats["tri_refs"] == triangles  # a BVH references each triangle once
    assert stats["nodes"] == 2 * stats["leaves"] - 1  # a full binary tree
    assert stats["bytes"] >= 32 * stats["nodes"]
    assert 1.0 <= stats["mean_tris_per_leaf"] <= 8.0
    assert stats["max_depth"] <= 2 * np.log2(triangles) + 4
    # A ray through the root tests its two children's boxes and at least one leaf's triangles.
    assert 2.0 <= stats["sah_cost"] < triangles


def test_coincident_triangles_build_with_bounded_depth():
    count = 20000
    vertices = np.tile(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32), (count, 1))
    indices = np.arange(3 * count, dtype=np.uint32).reshape(-1, 3)
    scene = tandem_core.Scene(vertices, indices)
    t0 = time.perf_counter()
    stats = scene.tree_stats("bvh")
    assert time.perf_counter() - t0 < 5.0
    # Median splits on identical centroids halve the range: depth ~ log2(N / leaf size).
    assert stats["max_depth"] <= int(np.ceil(np.log2(count))) + 1
    assert np.isfinite(stats["sah_cost"])
    hits = scene.intersect([[0.2, 0.2, 1.0]], [[0.0, 0.0, -1.0]])
    assert hits["prim"][0] >= 0 and hits["t"][0] == 1.0


def test_last_stats_count_work_per_ray(rng):
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    origins = np.zeros((1000, 3), np.float32)
    directions = rng.normal(size=(1000, 3)).astype(np.float32)
    scene.intersect(origins, directions)
    stats = scene.last_stats()
    assert stats["rays"] == 1000 and stats["traced_rays"] == 1000
    assert stats["box_tests"] >= 1000 and stats["tri_tests"] >= 1000  # every ray from inside hits
    assert stats["box_tests_per_ray"] == pytest.approx(stats["box_tests"] / 1000)
    assert stats["seconds"] > 0


def test_threads_give_identical_answers(rng):
    vertices, indices = sphere()
    scene = tandem_core.Scene(vertices, indices)
    origins = rng.uniform(-3, 3, (50000, 3)).astype(np.float32)
    directions = rng.normal(size=(50000, 3)).astype(np.float32)
    one = scene.intersect(origins, directions, threads=1)
    many = scene.intersect(origins, directions, threads=0)
    for key in ("t", "prim", "u", "v"):
        assert np.array_equal(one[key], many[key])


def test_the_build_is_deterministic(rng):
    vertices, indices = triangle_soup(rng, count=20000)
    first, second = (tandem_core.Scene(vertices, indices) for _ in range(2))
    a, b = first.tree_stats("bvh"), second.tree_stats("bvh")
    for key in ("nodes", "leaves", "max_depth", "mean_leaf_depth", "sah_cost"):
        assert a[key] == b[key], key
    origins = rng.uniform(-12, 12, (20000, 3)).astype(np.float32)
    directions = rng.normal(size=(20000, 3)).astype(np.float32)
    one, two = first.intersect(origins, directions), second.intersect(origins, directions)
    for key in ("t", "prim", "u", "v"):
        assert np.array_equal(one[key], two[key])


@pytest.mark.parametrize("scale", [1e-20, 1e30])
def test_extreme_scales_build_finite_trees(rng, scale):
    # Tiny and huge coordinates (the API's limit is 1e30), and both in one scene: the bin
    # grid must stay finite whatever the centroid extents.
    vertices, indices = triangle_soup(rng, count=5000)
    vertices = (vertices * (scale / np.abs(vertices).max())).astype(np.float32)
    vertices[:30] = np.float32(1e-30)  # a few triangles collapsed near the origin
    scene = tandem_core.Scene(vertices, indices)
    stats = scene.tree_stats("bvh")
    assert np.isfinite(stats["sah_cost"]) and stats["max_depth"] <= 81
    assert stats["tri_refs"] == len(indices)
    origins = np.zeros((64, 3), np.float32)
    directions = rng.normal(size=(64, 3)).astype(np.float32)
    hits = scene.intersect(origins, directions)
    reference = scene.intersect(origins, directions, tree="bsp")
    assert np.array_equal(hits["prim"] >= 0, reference["prim"] >= 0)
