"""Deterministic ray sets for benchmarks and tests: camera rays in 8x8 tiles, shadow rays
toward a point light, mirror reflection rays and cosine-hemisphere ambient-occlusion
rays from primary hits.
Everything is numpy; nothing here is timed."""

from dataclasses import dataclass

import numpy as np

# Bundles are 8x8 pixels (the paper's wide bundles) made of 2x2 packets; rays are emitted
# so that consecutive groups of 4, 16 and 64 rays are 2x2, 4x4 and 8x8 pixel blocks (the
# packets of a bundle in Morton order, as the renderer emits them): the 4x4 blocks are the
# 16-ray packets of AVX-512, and more coherent than 8x2 strips.
TILE = 8
PACKET = 2


@dataclass
class View:
    eye: tuple
    target: tuple
    up: tuple
    vertical_fov_degrees: float = 55.0


@dataclass
class RaySet:
    origins: np.ndarray  # (N, 3) float32
    directions: np.ndarray  # (N, 3) float32
    tmax: np.ndarray  # (N,) float32
    query: str  # "intersect" or "occluded"

    @property
    def count(self):
        return int(self.origins.shape[0])

    def take(self, index):
        """The rays at `index`, in that order, as contiguous arrays (the kernels read rows)."""
        return RaySet(
            np.ascontiguousarray(self.origins[index]),
            np.ascontiguousarray(self.directions[index]),
            np.ascontiguousarray(self.tmax[index]),
            self.query,
        )


def _basis(view):
    eye = np.asarray(view.eye, dtype=np.float64)
    forward = np.asarray(view.target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(view.up, dtype=np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return eye, forward, right, up


def _morton_rank(x, y, bits):
    """Morton (Z-order) index of cell (x, y) of a 2^bits x 2^bits grid: x bits even, y odd."""
    rank = np.zeros_like(x)
    for b in range(bits):
        rank |= ((x >> b) & 1) << (2 * b) | ((y >> b) & 1) << (2 * b + 1)
    return rank


def tile_order_pixels(width, height, tile=TILE, packet=PACKET):
    """Pixel coordinates (x, y) in bundle order: tile x tile blocks (8x8 by default) row by
    row; inside a block its 2x2 packets in Morton order; inside a packet its pixels row by row."""
    side = tile // packet
    bits = side.bit_length() - 1
    if side != 1 << bits:
        raise ValueError(f"tile / packet must be a power of two, got {tile} / {packet}")
    cells = np.arange(side * side)
    cell_x, cell_y = cells % side, cells // side
    order = np.argsort(_morton_rank(cell_x, cell_y, bits), kind="stable")
    ty, tx, k, iy, ix = np.meshgrid(
        np.arange(0, height, tile),
        np.arange(0, width, tile),
        np.arange(side * side),
        np.arange(packet),
        np.arange(packet),
        indexing="ij",
    )
    x = (tx + cell_x[order][k] * packet + ix).reshape(-1)
    y = (ty + cell_y[order][k] * packet + iy).reshape(-1)
    keep = (x < width) & (y < height)
    return x[keep], y[keep]


def camera_rays(view, width, height, tile=TILE):
    """Pinhole camera rays, one per pixel centre, in the bundle order of `tile` x `tile` blocks."""
    eye, forward, right, up = _basis(view)
    x, y = tile_order_pixels(width, height, tile)
    half_h = np.tan(np.radians(view.vertical_fov_degrees) / 2)
    half_w = half_h * width / height
    sx = ((x + 0.5) / width * 2 - 1) * half_w
    sy = ((y + 0.5) / height * 2 - 1) * half_h
    directions = forward[None, :] + sx[:, None] * right[None, :] + sy[:, None] * up[None, :]
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # C order: astype() of the broadcast view kept a column-major layout, which every trace
    # call then had to copy into rows (5 ms per 1M rays, serial, in the timed call).
    origins = np.ascontiguousarray(np.broadcast_to(eye, directions.shape), dtype=np.float32)
    n = directions.shape[0]
    return RaySet(origins, directions.astype(np.float32), np.full(n, np.inf, np.float32), "intersect")


def offset_ray_origin(points, normals):
    """numpy twin of the native offset_ray_origin (Wächter & Binder 2019)."""
    p = np.ascontiguousarray(points, dtype=np.float32)
    n = np.asarray(normals, dtype=np.float32)
    offset = (256.0 * n).astype(np.int32)
    bits = p.view(np.int32)
    moved = (bits + np.where(p < 0, -offset, offset)).astype(np.int32).view(np.float32)
    return np.where(np.abs(p) < 1.0 / 32.0, p + (1.0 / 65536.0) * n, moved).astype(np.float32)


@dataclass
class SurfaceHits:
    """Primary hits: points, normals facing the incoming ray, and which rays hit."""

    points: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    directions: np.ndarray  # of the rays that hit


def surface_hits(vertices, indices, rays, hits):
    mask = hits["prim"] >= 0
    prim = hits["prim"][mask]
    tri = indices[prim].astype(np.int64)
    p0 = vertices[tri[:, 0]].astype(np.float64)
    p1 = vertices[tri[:, 1]].astype(np.float64)
    p2 = vertices[tri[:, 2]].astype(np.float64)
    u = hits["u"][mask, None].astype(np.float64)
    v = hits["v"][mask, None].astype(np.float64)
    points = p0 + (p1 - p0) * u + (p2 - p0) * v
    normals = np.cross(p1 - p0, p2 - p0)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.where(length > 0, length, 1)
    flip = np.einsum("ij,ij->i", normals, rays.directions[mask]) > 0
    normals[flip] *= -1
    return SurfaceHits(points, normals, mask, rays.directions[mask].astype(np.float64))


def shadow_rays(surface, light_position):
    origins = offset_ray_origin(surface.points, surface.normals)
    directions = (np.asarray(light_position, dtype=np.float64)[None, :] - origins).astype(np.float32)
    n = origins.shape[0]
    # t in [0, 1] spans the segment to the light, as in the renderer.
    return RaySet(origins, directions, np.ones(n, np.float32), "occluded")


def reflection_rays(surface):
    """Mirror reflections of the primary rays at their hits: secondary rays in the order of
    their primary rays, so those of one flat surface stay together."""
    d = surface.directions
    n = surface.normals
    directions = d - 2.0 * np.einsum("ij,ij->i", d, n)[:, None] * n
    origins = offset_ray_origin(surface.points, surface.normals)
    count = origins.shape[0]
    return RaySet(origins, directions.astype(np.float32), np.full(count, np.inf, np.float32), "intersect")


# The AO samples of one 2x2 packet come from one random cell of the unit square, split into
# 4 strata (one per lane), as a packet renderer correlates the samples of neighbouring
# pixels; packets are independent of each other. 1/8: the cell side, small enough that a
# packet's 4 directions stay close on a flat surface.
AO_PACKET_CELL = 0.125
AO_LANE_OFFSETS = np.array([[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.75, 0.75]])


def _cosine_directions(samples, normals):
    """Cosine-weighted hemisphere directions about `normals` for unit-square `samples`
    (r1: the squared radius of the disc point, r2: its angle in turns)."""
    helper = np.where(np.abs(normals[:, :1]) > 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    tangent = np.cross(helper, normals)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    bitangent = np.cross(normals, tangent)
    r1, r2 = samples[:, 0], samples[:, 1]
    radius, phi = np.sqrt(r1), 2 * np.pi * r2
    local = np.stack([radius * np.cos(phi), radius * np.sin(phi), np.sqrt(np.maximum(0.0, 1 - r1))], axis=1)
    return local[:, :1] * tangent + local[:, 1:2] * bitangent + local[:, 2:] * normals


def ao_rays(surface, length, seed=7, cell_size=AO_PACKET_CELL):
    """One cosine-hemisphere ray per primary hit, 4 consecutive rays (a 2x2 packet) sharing
    one stratified sample cell of side `cell_size` (0: one sample for the whole packet, each
    lane's direction that sample in its own hit's frame)."""
    rng = np.random.default_rng(seed)
    n = surface.points.shape[0]
    groups = (n + 3) // 4
    cell = rng.random((groups, 2)) * (1.0 - cell_size)
    samples = (cell[:, None, :] + AO_LANE_OFFSETS[None, :, :] * cell_size).reshape(-1, 2)[:n]
    directions = _cosine_directions(samples, surface.normals)
    origins = offset_ray_origin(surface.points, surface.normals)
    return RaySet(origins, directions.astype(np.float32), np.full(n, length, np.float32), "occluded")


# The paper's AO workload (its section 4): about 200 hemisphere rays per AO point, packed
# into 2x2 packets. 196 = 14 x 14 strata, an even side so that 2x2 blocks tile the square.
AO_STRATA_SIDE = 14


def ao_rays_per_point(surface, length, side=AO_STRATA_SIDE, seed=9):
    """side x side cosine-hemisphere rays from every (side^2)-th primary hit (as many rays
    as the hits), one jittered sample per stratum; each 2x2 packet the 4 strata of one
    2x2 block, the most coherent packing of one point's rays (a diagnostic: the paper's
    AO packets, all four lanes from one origin)."""
    if side % 2:
        raise ValueError(f"the strata side must be even (2x2 blocks of strata), got {side}")
    per_point = side * side
    points = np.arange(0, surface.points.shape[0], per_point)
    block = np.array([[0, 0], [1, 0], [0, 1], [1, 1]])
    corners = np.array([[i, j] for j in range(0, side, 2) for i in range(0, side, 2)])
    strata = (corners[:, None, :] + block[None, :, :]).reshape(-1, 2)  # packet by packet
    jitter = np.random.default_rng(seed).random((points.size, per_point, 2))
    samples = ((strata[None, :, :] + jitter) / side).reshape(-1, 2)
    point_normals = surface.normals[points]
    directions = _cosine_directions(samples, np.repeat(point_normals, per_point, axis=0))
    origins = np.repeat(offset_ray_origin(surface.points[points], point_normals), per_point, axis=0)
    count = origins.shape[0]
    return RaySet(origins, directions.astype(np.float32), np.full(count, length, np.float32), "occluded")


def packets_in_random_order(rays, lanes=4, seed=3):
    """The same rays and packets, the whole packets in a random order (the partial last one
    stays last): no packet follows its neighbour, so single rays lose the path their
    neighbour has just walked (a diagnostic: what the benchmark's tile order gives them)."""
    packets = rays.count // lanes
    order = np.random.default_rng(seed).permutation(packets)
    whole = (order[:, None] * lanes + np.arange(lanes)).ravel()
    return rays.take(np.concatenate([whole, np.arange(packets * lanes, rays.count)]))


def rays_in_random_order(rays, seed=5):
    """The same rays in a random order, so each packet's lanes come from anywhere in the
    image (a diagnostic: what a packet costs once its lanes have parted, against single
    rays in the same order)."""
    return rays.take(np.random.default_rng(seed).permutation(rays.count))


def one_origin_per_packet(rays, lanes=4):
    """The rays with every whole packet's origins replaced by its first ray's: the packet's
    directions from one point (a diagnostic: what the spread of origins costs a packet)."""
    whole = rays.count - rays.count % lanes
    origins = rays.origins.copy()
    origins[:whole] = np.repeat(origins[:whole:lanes], lanes, axis=0)
    return RaySet(origins, rays.directions, rays.tmax, rays.query)
