"""Procedural test meshes."""

import numpy as np

from tools.scenes import box, grid, merge, uv_sphere

__all__ = ["box", "grid", "merge", "room_with_objects", "sphere", "triangle_soup", "uv_sphere"]


def sphere(center=(0.0, 0.0, 0.0), radius=2.0, rings=48, segments=96):
    return uv_sphere(center, radius, rings, segments)


def triangle_soup(rng, count=3000, extent=10.0, size=1.0):
    """Random, overlapping and intersecting triangles: no structure for the BVH to exploit."""
    centers = rng.uniform(-extent, extent, (count, 1, 3))
    vertices = (centers + rng.normal(scale=size, size=(count, 3, 3))).reshape(-1, 3).astype(np.float32)
    return vertices, np.arange(3 * count, dtype=np.uint32).reshape(-1, 3)


def room_with_objects():
    return merge(
        [
            box((-5, -5, -5), (5, 5, 5)),
            sphere((1.0, 0.5, -1.0), 1.5, 24, 48),
            box((-3, -3, -3), (-1, 0, 0)),
        ]
    )
