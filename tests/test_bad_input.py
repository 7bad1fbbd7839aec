"""Bad input raises ValueError with a message naming the problem; invalid rays miss."""

import numpy as np
import pytest

import tandem_core

TRI_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
TRI_I = np.array([[0, 1, 2]], np.uint32)


@pytest.mark.parametrize(
    ("vertices", "indices", "message"),
    [
        (np.zeros((3, 2), np.float32), TRI_I, "vertices must have shape"),
        (np.zeros(9, np.float32), TRI_I, "vertices must have shape"),
        (np.array([["a", "b", "c"]] * 3), TRI_I, "floating-point"),
        (TRI_V, np.array([[0, 1, 3]]), "out of range"),
        (TRI_V, np.array([[0, -1, 2]]), "out of range"),
        (TRI_V, np.array([[0.0, 1.0, 2.0]]), "must hold integers"),
        (TRI_V, np.array([0, 1, 2]), "indices must have shape"),
        (np.array([[0, 0, 0], [1, np.nan, 0], [0, 1, 0]], np.float32), TRI_I, "not finite"),
        (np.array([[0, 0, 0], [np.inf, 0, 0], [0, 1, 0]], np.float32), TRI_I, "not finite"),
    ],
)
def test_bad_scene_input_raises_value_error(vertices, indices, message):
    with pytest.raises(ValueError, match=message):
        tandem_core.Scene(vertices, indices)


def test_lists_and_float64_are_accepted():
    scene = tandem_core.Scene(TRI_V.astype(np.float64).tolist(), TRI_I.tolist())
    hits = scene.intersect([[0.2, 0.2, 1.0]], [[0.0, 0.0, -1.0]])
    assert hits["prim"][0] == 0 and hits["t"][0] == pytest.approx(1.0)


@pytest.fixture
def scene():
    return tandem_core.Scene(TRI_V, TRI_I)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"origins": np.zeros((2, 3)), "directions": np.zeros((3, 3))}, "same number of rows"),
        ({"origins": np.zeros((2, 4)), "directions": np.zeros((2, 4))}, "origins must have shape"),
        ({"origins": np.zeros((2, 3)), "directions": np.zeros((2, 3)), "tmax": np.ones(3)}, "tmax must be"),
        ({"origins": np.zeros((2, 3)), "directions": np.zeros((2, 3)), "tree": "kd"}, "unknown tree"),
        ({"origins": np.zeros((2, 3)), "directions": np.zeros((2, 3)), "mode": "warp"}, "unknown mode"),
    ],
)
def test_bad_ray_input_raises_value_error(scene, kwargs, message):
    with pytest.raises(ValueError, match=message):
        scene.intersect(**kwargs)
    with pytest.raises(ValueError, match=message):
        scene.occluded(**kwargs)


def test_invalid_rays_miss_without_nan(scene):
    nan, inf = np.nan, np.inf
    origins = np.array([[0.2, 0.2, 1]] * 7, np.float32)
    origins[0] = [nan, 0.2, 1]
    origins[1] = [inf, 0.2, 1]
    directions = np.array([[0, 0, -1]] * 7, np.float32)
    directions[2] = [0, 0, 0]
    directions[3] = [0, nan, -1]
    tmin = np.array([0, 0, 0, 0, 2.0, 0, nan], np.float32)  # row 4: tmin > tmax
    tmax = np.array([inf, inf, inf, inf, 1.0, inf, inf], np.float32)
    hits = scene.intersect(origins, directions, tmin=tmin, tmax=tmax)
    assert list(hits["prim"]) == [-1, -1, -1, -1, -1, 0, -1]
    assert np.isinf(hits["t"][hits["prim"] < 0]).all()
    assert list(scene.occluded(origins, directions, tmin=tmin, tmax=tmax)) == [False] * 5 + [True, False]
    assert scene.last_stats()["traced_rays"] == 1


def test_degenerate_triangles_never_hit():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], np.float32)
    indices = np.array([[0, 1, 2], [0, 0, 3], [3, 3, 3]], np.uint32)  # collinear, repeated vertices
    scene = tandem_core.Scene(vertices, indices)
    origins = np.array([[0.5, 0.0, 1.0], [0.0, 0.5, 1.0], [0.0, 1.0, 1.0]], np.float32)
    hits = scene.intersect(origins, np.array([[0, 0, -1]] * 3, np.float32))
    assert (hits["prim"] == -1).all()


def test_empty_scene_misses_everything():
    scene = tandem_core.Scene(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))
    hits = scene.intersect(np.zeros((4, 3)), np.ones((4, 3)))
    assert (hits["prim"] == -1).all()
    assert not scene.occluded(np.zeros((4, 3)), np.ones((4, 3))).any()
    assert scene.tree_stats("bvh")["nodes"] == 1


def test_parallel_probe_times_its_work_and_rejects_bad_arguments():
    # Ten times the steps take several times as long: the loop runs, it is not folded away.
    short = min(tandem_core.parallel_probe(1, 1_000_000) for _ in range(3))
    long = min(tandem_core.parallel_probe(1, 10_000_000) for _ in range(3))
    assert long > 4 * short > 0.0
    assert tandem_core.parallel_probe(2, 100_000) > 0.0
    with pytest.raises(ValueError, match="threads must be between"):
        tandem_core.parallel_probe(5000)
    with pytest.raises(ValueError, match="steps must be at most"):
        tandem_core.parallel_probe(1, 10**12)
