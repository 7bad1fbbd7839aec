"""Meshes that defeat naive kd-tree builders (coincident triangles, fans, slivers,
coplanar grids, far outliers, zero-area triangles): the BSP must build them within its
time, depth and reference bounds. `count` scales the size of each."""

import numpy as np

from .scenes import grid, uv_sphere


def stiff_meshes(rng, count=20000):
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    coincident = (np.tile(tri, (count, 1)), np.arange(3 * count, dtype=np.uint32).reshape(-1, 3))
    spokes = max(count // 5, 8)
    angles = np.linspace(0, 2 * np.pi, spokes + 1)
    fan_v = np.concatenate([[[0, 0, 0]], np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])])
    fan_i = np.column_stack([np.zeros(spokes), np.arange(1, spokes + 1), np.arange(2, spokes + 2)])
    fan = (fan_v.astype(np.float32), fan_i.astype(np.uint32))
    x = np.linspace(0, 1, max(count // 7, 8))
    sliver_v = np.stack(
        [
            np.column_stack([x, 0 * x, 0 * x]),
            np.column_stack([x + 1e-4, 0 * x, 0 * x]),
            np.column_stack([x, 0 * x + 50.0, 0 * x + 1e-3]),
        ],
        axis=1,
    ).reshape(-1, 3)
    slivers = (sliver_v.astype(np.float32), np.arange(len(sliver_v), dtype=np.uint32).reshape(-1, 3))
    side = max(int(np.sqrt(count / 2) * 1.5), 4)
    coplanar = grid(side, size=5.0)
    v, f = uv_sphere((0.0, 0.0, 0.0), 2.0, 48, 96)
    far = (
        np.concatenate([v, [[1e6, 1e6, 1e6], [1e6 + 1, 1e6, 1e6], [1e6, 1e6 + 1, 1e6]]]).astype(np.float32),
        np.concatenate([f, [[len(v), len(v) + 1, len(v) + 2]]]).astype(np.uint32),
    )
    zeros = max(count // 7, 8)
    zero_area = (
        np.repeat(rng.uniform(-1, 1, (zeros, 1, 3)), 3, axis=1).reshape(-1, 3).astype(np.float32),
        np.arange(3 * zeros, dtype=np.uint32).reshape(-1, 3),
    )
    return {
        "coincident": coincident,
        "fan": fan,
        "slivers": slivers,
        "coplanar_grid": coplanar,
        "far_outlier": far,
        "zero_area": zero_area,
    }
