"""Embree (embreex, robust scene) as the oracle for hit queries, and a float64
ray/triangle test to tell real disagreements from ties on coincident triangles."""

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from tools.robustness import t_of_triangle

# Hit distances are compared relative to the magnitude of the hit point's coordinates
# (in units of |dir|): near a far-off origin, t itself can be tiny while its error is set
# by the float spacing of the coordinates.
T_TOLERANCE = 1e-4
# Slack on barycentrics when re-testing a triangle in float64: hits within this of an edge
# count as on it (shared edges are ties too).
EDGE_SLACK = 1e-6


class Embree:
    def __init__(self, vertices, indices):
        self.scene = rtcore_scene.EmbreeScene(robust=True)
        TriangleMesh(self.scene, np.asarray(vertices, np.float32), np.asarray(indices, np.int32))

    def intersect(self, origins, directions, tmax=None):
        dists = None if tmax is None else np.asarray(tmax, np.float32).copy()
        out = self.scene.run(np.asarray(origins, np.float32), np.asarray(directions, np.float32), dists=dists, output=1)
        prim = out["primID"].astype(np.int32)
        return {"prim": prim, "t": np.where(prim >= 0, out["tfar"], np.inf)}

    def occluded(self, origins, directions, tmax):
        dists = np.asarray(tmax, np.float32).copy()
        return (
            self.scene.run(
                np.asarray(origins, np.float32), np.asarray(directions, np.float32), dists=dists, query="OCCLUDED"
            )
            != -1
        )


def ray_triangle_t64(vertices, indices, prims, origins, directions):
    """float64 t where each ray's line crosses its triangle (edges widened by EDGE_SLACK), else nan."""
    return t_of_triangle(vertices, indices, np.asarray(prims), origins, directions, slack=EDGE_SLACK)


def t_scale(origins, directions, t):
    """Magnitude against which a hit distance is judged (see T_TOLERANCE)."""
    reach = np.abs(np.asarray(origins, np.float64)).max(axis=1) / np.linalg.norm(directions, axis=1)
    return np.maximum(np.abs(t), reach)


def compare_hits(ours, reference, mesh=None, rays=None, min_agree=0.9999):
    """Asserts that hits agree with Embree and returns (strict agreement, with verified ties).

    Strict: same hit/miss and primitive. A different primitive counts as a tie only if,
    re-tested in float64, each ray also crosses the other's triangle at the same distance
    (coincident duplicate triangles, shared edges); `mesh` and `rays` enable that check.
    """
    same = ours["prim"] == reference["prim"]
    strict = float(np.mean(same))
    tied = same.copy()
    differ = np.nonzero(~same & (ours["prim"] >= 0) & (reference["prim"] >= 0))[0]
    if differ.size and mesh is not None:
        vertices, indices = mesh
        origins, directions = rays
        o, d = origins[differ], directions[differ]
        t_ref_on_ours = ray_triangle_t64(vertices, indices, ours["prim"][differ], o, d)
        t_ours_on_ref = ray_triangle_t64(vertices, indices, reference["prim"][differ], o, d)
        scale = t_scale(o, d, ours["t"][differ])
        tie = (
            (np.abs(t_ref_on_ours - ours["t"][differ]) <= T_TOLERANCE * scale)
            & (np.abs(t_ours_on_ref - reference["t"][differ]) <= T_TOLERANCE * scale)
            & (np.abs(ours["t"][differ] - reference["t"][differ]) <= T_TOLERANCE * scale)
        )
        tied[differ] = tie
    with_ties = float(np.mean(tied))
    assert with_ties >= min_agree, (
        f"only {with_ties:.6f} of rays agree with Embree (same primitive {strict:.6f}, ties counted)"
    )
    both = same & (ours["prim"] >= 0)
    if both.any() and rays is not None:
        origins, directions = rays
        scale = t_scale(origins[both], directions[both], reference["t"][both])
        worst = float(np.max(np.abs(ours["t"][both] - reference["t"][both]) / scale))
        assert worst <= T_TOLERANCE, f"t differs from Embree by up to {worst:.3g} (relative to the hit scale)"
    return strict, with_ties


def assert_same_answers(scene, candidates, origins, directions, tmin=0.0, tmax=np.inf):
    """Asserts that every (tree, mode) in `candidates` returns the BVH single-ray answers,
    bit for bit (primitive, t, u, v; occlusion), and returns those answers."""
    ref = scene.intersect(origins, directions, tmin=tmin, tmax=tmax, tree="bvh", mode="single")
    ref_occ = scene.occluded(origins, directions, tmin=tmin, tmax=tmax, tree="bvh", mode="single")
    hit = ref["prim"] >= 0
    for tree, mode in candidates:
        name = f"{tree}/{mode}"
        got = scene.intersect(origins, directions, tmin=tmin, tmax=tmax, tree=tree, mode=mode)
        bad = np.nonzero(got["prim"] != ref["prim"])[0]
        assert bad.size == 0, f"{name}: {bad.size} rays differ in primitive, first {bad[:5]}"
        assert np.array_equal(got["t"][hit], ref["t"][hit]), f"{name}: t differs"
        assert np.array_equal(got["u"][hit], ref["u"][hit]) and np.array_equal(got["v"][hit], ref["v"][hit])
        assert np.isinf(got["t"][~hit]).all()
        occ = scene.occluded(origins, directions, tmin=tmin, tmax=tmax, tree=tree, mode=mode)
        assert np.array_equal(occ, ref_occ), f"{name}: {np.sum(occ != ref_occ)} occlusion answers differ"
    return ref
