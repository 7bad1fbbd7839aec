"""Small scenes for the native renderer, described the way the Blender export hands them over."""

import numpy as np
from meshes import grid

import tandem_core
from tools.scenes import box, merge, point_lights


def ortho_down_camera(center=(0.0, 0.0, 10.0), half_size=2.0):
    """Orthographic camera above the z=0 plane, looking straight down (-z)."""
    return {
        "position": np.array(center, np.float32),
        "right": np.array([1, 0, 0], np.float32),
        "up": np.array([0, 1, 0], np.float32),
        "back": np.array([0, 0, 1], np.float32),
        "window": np.array([-half_size, half_size, -half_size, half_size], np.float32),
        "orthographic": True,
        "clip_start": 0.01,
        "clip_end": 100.0,
    }


def plane_scene(with_blocker=False):
    parts = [grid(8, size=5.0)]
    if with_blocker:
        parts.append(box((-0.5, -0.5, 1.0), (0.5, 0.5, 1.2)))
    vertices, indices = merge(parts)
    return vertices, indices


def make_job(
    vertices,
    indices,
    width=64,
    height=64,
    camera=None,
    albedo=(0.5, 0.5, 0.5),
    lights=None,
    base_colors=None,
    triangle_material=None,
    world_color=(0.1, 0.2, 0.3),
    **kwargs,
):
    """A RenderJob over (vertices, indices); one grey material unless `base_colors` and
    `triangle_material` say otherwise; `lights` is a list of (position, intensity) point
    lights or RenderJob's lights dict; extra keywords go to RenderJob."""
    scene = tandem_core.Scene(vertices, indices)
    if lights is None:
        lights = [((0.0, 0.0, 2.0), (10.0, 10.0, 10.0))]
    if not isinstance(lights, dict):  # [(position, intensity in W/sr), ...] of point lights
        lights = point_lights([p for p, _ in lights], [i for _, i in lights])
    job = tandem_core.RenderJob(
        scene,
        width=width,
        height=height,
        camera=camera or ortho_down_camera(),
        base_colors=np.array([albedo] if base_colors is None else base_colors, np.float32).reshape(-1, 3),
        triangle_material=np.zeros(len(indices), np.uint32) if triangle_material is None else triangle_material,
        lights=lights,
        world_color=np.array(world_color, np.float32),
        **kwargs,
    )
    return job


def render_image(job, width, height):
    """Runs a job to completion and assembles its tiles; also returns how often each pixel came."""
    image, _, coverage = render_with_passes(job, width, height)
    return image, coverage


def render_with_passes(job, width, height):
    """As render_image, plus the whole-image buffers of the passes the job computes
    (name -> (height, width, channels)); pixels outside a border region stay 0."""
    job.start()
    image = np.zeros((height, width, 4), np.float32)
    passes = {}
    coverage = np.zeros((height, width), np.int32)
    while True:
        tiles = job.wait_tiles(0.05)
        for x, y, w, h, rgba, _samples, tile_passes in tiles:
            image[y : y + h, x : x + w] = rgba
            coverage[y : y + h, x : x + w] += 1
            for name, values in tile_passes.items():
                whole = passes.setdefault(name, np.zeros((height, width, values.shape[2]), np.float32))
                whole[y : y + h, x : x + w] = values
        if job.stats()["finished"] and not tiles:
            break
    job.join()
    return image, passes, coverage


def mean_and_standard_error(values):
    """The mean of independent estimates (renders with different seeds) and its standard
    error, from their spread."""
    values = np.asarray(values, np.float64)
    return float(values.mean()), float(values.std(ddof=1) / np.sqrt(len(values)))
