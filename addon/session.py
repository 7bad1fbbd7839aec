"""One render of one view layer: export, start the native job, stream tiles back."""

import time

import tandem_core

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
    render = scene.render
    scale = render.resolution_percentage / 100.0
    return max(1, int(render.resolution_x * scale)), max(1, int(render.resolution_y * scale))


def _threads(scene):
    render = scene.render
    return render.threads if render.threads_mode == "FIXED" else 0


def render_frame(engine, depsgraph):
    LAST_STATS.clear()
    LAST_REPORTS.clear()
    scene = depsgraph.scene
    settings = scene.tandem
    width, height = resolution(scene)

    t_export = time.perf_counter()
    exported = export_scene(depsgraph, width, height)
    export_seconds = time.perf_counter() - t_export
    for warning in exported.warnings:
        report(engine, "WARNING", f"Tandem: {warning}")

    native_scene = tandem_core.Scene(exported.mesh.vertices, exported.mesh.indices)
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
        corner_uvs=exported.mesh.corner_uvs,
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
    layer_name = depsgraph.view_layer.name
    triangles = scene_stats["triangles"]
    engine.update_stats(
        "", f"Tandem | {triangles:,} triangles, {scene_stats['export_bytes'] / 2**20:.0f} MiB | building trees"
    )
    job.start()
    try:
        _stream_tiles(engine, job, layer_name, triangles)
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


def _stream_tiles(engine, job, layer_name, triangles):
    cancelled = False
    while True:
        tiles = job.wait_tiles(POLL_SECONDS)
        for x, y, w, h, rgba, _samples in tiles:
            result = engine.begin_result(x, y, w, h, layer=layer_name)
            result.layers[0].passes["Combined"].rect.foreach_set(rgba.reshape(-1))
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
