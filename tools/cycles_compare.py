"""Error against run time, Tandem and Cycles side by side (`build.py bench --error-vs-time
--cycles`): one direct-lighting scene rendered inside headless Blender (bpy) by both
engines at 1, 2, 4, ... samples per pixel, each render a full `bpy.ops.render.render`
call (scene export or sync included), on the same number of threads.

The scene is the one the Cycles agreement tests use: a white and a coloured floor under a
white slab, lit by a tilted square area light (soft shadows: the noise to converge), seen
from above; Cycles direct light only (max bounces 0), a one-pixel box filter, no
denoising, no adaptive sampling -- the models agree there (tests/test_lights_cycles.py).

Each engine's error is measured against its own high-sample reference (both are unbiased
estimates of nearly the same image; their small disagreement, reported as
`reference_gap`, would otherwise put a floor under the curves), so the curves compare how
fast each engine removes noise. "Time to equal error": for each Tandem render, the time
Cycles needs for the same relative RMSE, interpolated on its log-log curve.
Records: error_vs_time with strategy "cycles" or "tandem", scene "direct-light".
"""

import itertools
import math
import tempfile
from pathlib import Path

import numpy as np

SCENE = "direct-light"
# The references' seed differs from the measured renders', so their noise is independent
# (with one seed a 256-spp render would share its samples with the reference).
MEASURED_SEED = 1
REFERENCE_SEED = 987654
WHITE = (0.8, 0.8, 0.8)
COLORED = (0.2, 0.5, 0.8)


def _build_scene(size):
    import bpy

    from tools import blender_scenes

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    camera = blender_scenes._add_camera((0, 0, 10), (0, 0, 0), (0, 1, 0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 4.0
    blender_scenes._set_world((0.0, 0.0, 0.0), strength=0.0)
    white = blender_scenes._principled("White", WHITE)
    colored = blender_scenes._principled("Colored", COLORED)
    blender_scenes._add_mesh_object(
        "White Floor", [(-5, -5, 0), (0, -5, 0), (0, 5, 0), (-5, 5, 0)], [(0, 1, 2, 3)], white
    )
    blender_scenes._add_mesh_object(
        "Colored Floor", [(0, -5, 0), (5, -5, 0), (5, 5, 0), (0, 5, 0)], [(0, 1, 2, 3)], colored
    )
    blender_scenes._add_mesh_object("Blocker", *blender_scenes._box((-0.5, -0.4, 0.5), (0.3, 0.4, 0.6)), white)
    light = bpy.data.lights.new("Area", type="AREA")
    light.energy = 80.0
    light.shape = "SQUARE"
    light.size = 1.0
    obj = bpy.data.objects.new("Area", light)
    obj.location = (0.2, 0.1, 2.0)
    obj.rotation_euler = (0.25, -0.15, 0.4)
    obj.visible_camera = False
    obj.visible_glossy = False
    scene.collection.objects.link(obj)
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    return scene


def _use_tandem(scene, samples, threads, seed):
    scene.render.engine = "TANDEM"
    scene.tandem.samples = samples
    scene.tandem.seed = seed
    scene.tandem.max_depth = 1
    scene.tandem.ao_samples = 0
    scene.tandem.gi_bounces = 0
    scene.tandem.time_limit = 0.0
    scene.tandem.noise_threshold = 0.0
    _threads(scene, threads)


def _use_cycles(scene, samples, threads, seed):
    scene.render.engine = "CYCLES"
    cycles = scene.cycles
    cycles.device = "CPU"
    cycles.samples = samples
    cycles.seed = seed
    cycles.use_denoising = False
    cycles.use_adaptive_sampling = False
    cycles.pixel_filter_type = "BOX"
    cycles.filter_width = 1.0
    for bounces in ("max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces", "volume_bounces"):
        setattr(cycles, bounces, 0)
    cycles.transparent_max_bounces = 0
    cycles.time_limit = 0.0
    _threads(scene, threads)


def _threads(scene, threads):
    scene.render.threads_mode = "FIXED" if threads else "AUTO"
    if threads:
        scene.render.threads = threads


def _render(scene, folder):
    """One timed render through Blender; returns (seconds, (H, W, 3) linear float64 image)."""
    import time

    from tools.blender_scenes import render_to_pixels

    t0 = time.perf_counter()
    pixels = render_to_pixels(scene, Path(folder) / "render.exr")
    seconds = time.perf_counter() - t0
    return seconds, pixels[..., :3].astype(np.float64)


def _engines(scene, threads):
    """Engine name -> use(samples, seed): sets the scene up to render with that engine."""
    return {
        "tandem": lambda n, seed: _use_tandem(scene, n, threads, seed),
        "cycles": lambda n, seed: _use_cycles(scene, n, threads, seed),
    }


def run_cycles_error_vs_time(args, records):
    """Appends error_vs_time records for Tandem and Cycles on the direct-light scene."""
    try:
        import bpy  # noqa: F401
    except ImportError as error:
        print(f"skipping the Cycles comparison: {error}")
        return
    import addon
    from addon import session
    from tools.convergence import errors

    addon.register()
    try:
        size = args.error_resolution[0]
        scene = _build_scene(size)
        counts = [2**k for k in range(int(math.log2(args.error_samples)) + 1)]
        with tempfile.TemporaryDirectory() as folder:
            references = {}
            for name, use in _engines(scene, args.threads).items():
                use(args.reference_samples, REFERENCE_SEED)
                references[name] = _render(scene, folder)[1]
            gap = errors(references["tandem"], references["cycles"])["relative_rmse"]
            for name, use in _engines(scene, args.threads).items():
                for samples in counts:
                    use(samples, MEASURED_SEED)
                    seconds, image = _render(scene, folder)
                    estimate = session.LAST_STATS.get("estimated_error") if name == "tandem" else None
                    records.append(
                        {
                            "kind": "error_vs_time",
                            "scene": SCENE,
                            "strategy": name,
                            "samples": samples,
                            "seconds": seconds,
                            "estimated_error": estimate,
                            "threads": args.threads,
                            "resolution": f"{size}x{size}",
                            "reference_samples": args.reference_samples,
                            "reference_gap": gap,
                            **errors(image, references[name]),
                        }
                    )
                print(f"[bench] error-vs-time {SCENE} {name}: {counts[-1]} spp")
    finally:
        addon.unregister()


def time_to_equal_error(records):
    """Per Tandem render of the direct-light scene: (samples, seconds, error, Cycles'
    seconds for that error by log-log interpolation, or None outside Cycles' range)."""
    rows = [r for r in records if r["kind"] == "error_vs_time" and r["scene"] == SCENE]
    # In sample order: the first segment of Cycles' curve that reaches the error.
    cycles = [
        (r["relative_rmse"], r["seconds"])
        for r in sorted(rows, key=lambda r: r["samples"])
        if r["strategy"] == "cycles"
    ]
    out = []
    for r in (r for r in rows if r["strategy"] == "tandem"):
        error = r["relative_rmse"]
        cycles_seconds = None
        for (e0, s0), (e1, s1) in itertools.pairwise(cycles):
            if e0 >= error >= e1 and e0 > e1 > 0:
                f = math.log(e0 / error) / math.log(e0 / e1)
                cycles_seconds = math.exp(math.log(s0) + f * (math.log(s1) - math.log(s0)))
                break
        out.append((r["samples"], r["seconds"], error, cycles_seconds))
    return out


def cycles_markdown(records):
    rows = time_to_equal_error(records)
    if not rows:
        return ""
    gap = next(r["reference_gap"] for r in records if r["kind"] == "error_vs_time" and r["scene"] == SCENE)
    lines = [
        f"Direct-light scene, Tandem and Cycles in the same Blender process; the two references differ by "
        f"{100 * gap:.2f} % relative RMS.",
        "",
        "| Tandem spp | Tandem s | relative RMSE | Cycles s for that error | Cycles / Tandem time |",
        "|---:|---:|---:|---:|---:|",
    ]
    for samples, seconds, error, cycles_seconds in rows:
        shown = f"{cycles_seconds:.3f}" if cycles_seconds else "outside Cycles' range"
        ratio = f"{cycles_seconds / seconds:.2f}x" if cycles_seconds else ""
        lines.append(f"| {samples} | {seconds:.3f} | {error:.4f} | {shown} | {ratio} |")
    return "\n".join(lines) + "\n"
