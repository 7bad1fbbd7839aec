"""One render of one view layer: export, start the native job, stream tiles back."""

import time

import numpy as np

import tandem_core

from . import passes
from .export import export_scene

# How long one wait for tiles may block: bounds the delay between Esc and cancellation.
POLL_SECONDS = 0.05

# Statistics of the last finished render, for scripts and `build.py render`; empty after
# a render that failed.
LAST_STATS = {}
# (level, message) of every report of the last render, as given to Blender: headless
# Blender raises only for errors and prints the rest, so tests and scripts read them here.
# A render Blender refuses before it calls the engine (no camera) leaves both as they were.
LAST_REPORTS = []


def report(engine, level, message):
    """engine.report, remembered in LAST_REPORTS. level: 'INFO', 'WARNING' or 'ERROR'."""
    LAST_REPORTS.append((level, message))
    engine.report({level}, message)


def cancel_requested(engine):
    """Whether the user asked to stop. Tests replace this to cancel headlessly."""
    return engine.test_break()


def resolution(scene):
    """The image size, as Blender computes it: size * percentage / 100 in integers."""
    render = scene.render
    percentage = render.resolution_percentage
    return max(1, render.resolution_x * percentage // 100), max(1, render.resolution_y * percentage // 100)


def border_region(scene, width, height):
    """The pixels a border render traces, (x, y, w, h) with rows bottom-up, or None for the
    whole image. Blender computes its render result's rectangle the same way (float border
    times image size, truncated), and begin_result's coordinates are relative to it."""
    render = scene.render
    if not render.use_border:
        return None
    x0, x1 = (int(np.float32(v) * np.float32(width)) for v in (render.border_min_x, render.border_max_x))
    y0, y1 = (int(np.float32(v) * np.float32(height)) for v in (render.border_min_y, render.border_max_y))
    x0, y0 = min(max(x0, 0), width - 1), min(max(y0, 0), height - 1)
    x1, y1 = min(max(x1, x0 + 1), width), min(max(y1, y0 + 1), height)
    if (x0, y0, x1, y1) == (0, 0, width, height):
        return None
    return x0, y0, x1 - x0, y1 - y0


def _threads(scene):
    render = scene.render
    return render.threads if render.threads_mode == "FIXED" else 0


def render_frame(engine, depsgraph):
    LAST_STATS.clear()
    LAST_REPORTS.clear()
    scene = depsgraph.scene
    settings = scene.tandem
    width, height = resolution(scene)
    region = border_region(scene, width, height)
    view_layer = depsgraph.view_layer
    layer_passes = passes.enabled(view_layer)

    t_export = time.perf_counter()
    exported = export_scene(depsgraph, width, height)
    export_seconds = time.perf_counter() - t_export
    for warning in exported.warnings:
        report(engine, "WARNING", f"Tandem: {warning}")

    # The trees are built lazily on the render's threads (Blender's -t N).
    native_scene = tandem_core.Scene(exported.mesh.vertices, exported.mesh.indices, build_threads=_threads(scene))
    job = tandem_core.RenderJob(
        native_scene,
        width=width,
        height=height,
        camera=exported.camera.as_dict(),
        **exported.materials.arrays(),
        triangle_material=exported.mesh.triangle_material,
        lights=exported.lights.arrays(),
        world_color=exported.world_color,
        corner_normals=exported.mesh.corner_normals,
        terminator_offset=exported.mesh.terminator_offset,
        corner_uvs=exported.mesh.corner_uvs,
        corner_tangents=exported.mesh.corner_tangents,
        corner_coords=exported.mesh.corner_coords,
        samples=settings.samples,
        time_limit=settings.time_limit,
        noise_threshold=settings.noise_threshold,
        seed=settings.seed,
        threads=_threads(scene),
        tile_size=settings.tile_size,
        transparent_background=scene.render.film_transparent,
        strategy=settings.strategy,
        max_depth=settings.max_depth,
        ao_samples=settings.ao_samples,
        ao_distance=settings.ao_distance,
        gi_bounces=settings.gi_bounces,
        passes=[p.native for p in layer_passes],
        pass_alpha_threshold=view_layer.pass_alpha_threshold,
        region=region,
    )
    scene_stats = {
        "triangles": exported.mesh.triangle_count,
        "instances": exported.mesh.instances,
        "unique_meshes": exported.mesh.unique_meshes,
        "lights": exported.lights.count,
        "materials": len(exported.materials.surfaces) - 1,
        "export_seconds": export_seconds,
        "export_bytes": exported.mesh.nbytes,
    }
    # The native scene and job hold their own copies now: dropping the exported arrays
    # (about 60 B per triangle) lowers the peak memory of a large scene while its trees build.
    del exported
    triangles = scene_stats["triangles"]
    engine.update_stats(
        "", f"Tandem | {triangles:,} triangles, {scene_stats['export_bytes'] / 2**20:.0f} MiB | building trees"
    )
    passes.add_to_result(engine, view_layer)
    job.start()
    try:
        _stream_tiles(engine, job, view_layer.name, triangles, region[:2] if region else (0, 0))
    finally:
        job.cancel()
        job.join()

    stats = job.stats()
    if stats["error"]:
        raise RuntimeError(stats["error"])
    stats.update(
        scene_stats,
        width=width,
        height=height,
        samples=stats["samples_done"],
        samples_requested=settings.samples,
    )
    LAST_STATS.update(stats)
    state = "cancelled" if stats["cancelled"] else f"done ({stats['stop_reason']})"
    engine.update_stats(
        "",
        f"Tandem | {state} | {stats['triangles']:,} triangles, {stats['export_bytes'] / 2**20:.0f} MiB | "
        f"{describe_trees(stats)} | "
        f"render {stats['render_seconds']:.2f} s | {describe_ray_types(stats)} | "
        f"{describe_error(stats['estimated_error'])}",
    )


def describe_trees(stats):
    """Which trees the render built, in how long and how much memory."""
    built = [
        f"{name.upper()} {tree['seconds']:.2f} s {tree['bytes'] / 2**20:.1f} MiB"
        for name, tree in stats["trees"].items()
        if tree["built"]
    ]
    return ", ".join(built) or "no tree built"


def describe_ray_types(stats):
    """Rays traced per type with their speed and route, e.g. 'primary 1.2M 20.1 Mrays/s (bvh bundle)'."""
    parts = [
        f"{name} {t['rays'] / 1e6:.2f}M {t['mrays_per_s']:.1f} Mrays/s ({t['tree']} {t['mode']})"
        for name, t in stats["ray_types"].items()
        if t["rays"]
    ]
    return ", ".join(parts) or "no rays"


def describe_error(estimate):
    """Blender status text for the estimated relative RMS error of the image."""
    if estimate is None:
        return "error: n/a (1 sample)"
    return f"est. error {100.0 * estimate:.2f} %"


def describe_progress(stats):
    """'pass 3 | 8 spp | 1.25 s | est. error 2.10 %' after each finished pass."""
    if not stats["passes"]:
        return "first pass"
    last = stats["passes"][-1]
    return (
        f"pass {len(stats['passes'])} | {last['samples']} spp | {last['seconds']:.2f} s | "
        f"{describe_error(last['estimated_error'])}"
    )


def _stream_tiles(engine, job, layer_name, triangles, origin):
    """Hands each finished tile to Blender. `origin`: the border region's corner, which is
    (0, 0) of Blender's render result in a border render."""
    cancelled = False
    while True:
        tiles = job.wait_tiles(POLL_SECONDS)
        for x, y, w, h, rgba, _samples, tile_passes in tiles:
            result = engine.begin_result(x - origin[0], y - origin[1], w, h, layer=layer_name)
            layer = result.layers[0]
            layer.passes["Combined"].rect.foreach_set(rgba.reshape(-1))
            for native_name, values in tile_passes.items():
                layer.passes[passes.BY_NATIVE_NAME[native_name].name].rect.foreach_set(values.reshape(-1))
            engine.end_result(result)
        stats = job.stats()
        engine.update_progress(stats["progress"])
        if tiles:
            engine.update_stats("", f"Tandem | {triangles:,} triangles | {describe_progress(stats)}")
        if not cancelled and cancel_requested(engine):
            job.cancel()
            cancelled = True
        if stats["finished"] and not tiles:
            return
