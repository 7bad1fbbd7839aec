"""Error against run time (`build.py bench --error-vs-time`): renders one scene
progressively with each strategy and measures, after every pass, the error against a
high-sample reference next to the renderer's own estimate (which needs no reference).

Records: {"kind": "error_vs_time", "scene", "strategy", "samples", "seconds", "rmse",
"relmse", "relative_rmse", "estimated_error"} per pass. `rmse` is absolute (linear
radiance), `relmse` the mean of (x - ref)^2 / (ref^2 + 0.01) over pixels and channels,
`relative_rmse` = sqrt(sum (x - ref)^2 / sum ref^2), the quantity the renderer estimates.
All strategies render the same image, so their curves differ only in time.
"""

import math

import numpy as np

import tandem_core
from tools.scenes import load_scene, point_lights
from tools.walkthrough import STRATEGIES, camera_dict

# relMSE's guard against division by ~0 in dark pixels (the usual 0.01, in radiance^2).
RELMSE_EPSILON = 0.01
# The reference's seed differs from the measured renders', so its noise is independent.
REFERENCE_SEED = 987654321
MEASURED_SEED = 1


def _job(native, view, width, height, light, diagonal, samples, seed, strategy, threads):
    watts = 0.5 * 4 * math.pi**2 * (diagonal / 3) ** 2 / 0.8
    return tandem_core.RenderJob(
        native,
        width=width,
        height=height,
        camera=camera_dict(view, width, height),
        base_colors=np.array([[0.7, 0.7, 0.7]], np.float32),
        triangle_material=np.zeros(native.triangle_count, np.uint32),
        lights=point_lights([light], np.full((1, 3), watts / (4 * math.pi), np.float32)),
        world_color=np.array([0.4, 0.45, 0.5], np.float32),
        samples=samples,
        seed=seed,
        threads=threads,
        strategy=strategy,
        ao_samples=1,
        ao_distance=0.2 * diagonal,
        gi_bounces=1,
    )


def render_passes(job, width, height):
    """Runs `job`; returns [(samples, image)] after each pass, and the final stats."""
    job.start()
    image = np.zeros((height, width, 4), np.float32)
    tile_samples = {}
    snapshots = []
    while True:
        tiles = job.wait_tiles(0.05)
        for x, y, w, h, rgba, samples, _passes in tiles:
            image[y : y + h, x : x + w] = rgba
            tile_samples[(x, y)] = samples
        stats = job.stats()
        total = stats["tiles_total"]
        if len(tile_samples) == total:
            low = min(tile_samples.values())
            if low == max(tile_samples.values()) and (not snapshots or snapshots[-1][0] < low):
                snapshots.append((low, image.copy()))
        if stats["finished"] and not tiles:
            break
    job.join()
    return snapshots, job.stats()


def errors(image, reference):
    x, r = image[..., :3].astype(np.float64), reference[..., :3].astype(np.float64)
    diff2 = (x - r) ** 2
    return {
        "rmse": float(np.sqrt(diff2.mean())),
        "relmse": float(np.mean(diff2 / (r**2 + RELMSE_EPSILON))),
        "relative_rmse": float(np.sqrt(diff2.sum() / max((r**2).sum(), 1e-30))),
    }


def run_error_vs_time(name, args, records):
    try:
        spec, mesh = load_scene(name, args.scenes_dir)
    except FileNotFoundError as error:
        print(f"skipping error-vs-time {name}: {error}")
        return
    native = tandem_core.Scene(mesh.vertices, mesh.indices)
    native.tree_stats("bvh")  # both trees built before anything is timed
    native.tree_stats("bsp")
    width, height = args.error_resolution
    diagonal = float(np.linalg.norm(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)))
    common = (native, spec.view, width, height, spec.light, diagonal)
    reference_job = _job(*common, args.reference_samples, REFERENCE_SEED, "coupled", 0)
    reference_snapshots, _ = render_passes(reference_job, width, height)
    reference = reference_snapshots[-1][1]
    for strategy in STRATEGIES:
        job = _job(*common, args.error_samples, MEASURED_SEED, strategy, args.threads)
        snapshots, stats = render_passes(job, width, height)
        passes = {p["samples"]: p for p in stats["passes"]}
        for samples, image in snapshots:
            p = passes[samples]
            records.append(
                {
                    "kind": "error_vs_time",
                    "scene": spec.name,
                    "strategy": strategy,
                    "samples": samples,
                    "seconds": p["seconds"],
                    "estimated_error": p["estimated_error"],
                    "threads": args.threads,
                    "resolution": f"{width}x{height}",
                    "reference_samples": args.reference_samples,
                    **errors(image, reference),
                }
            )
        print(f"[bench] error-vs-time {spec.name} {strategy}: {stats['render_seconds']:.1f} s")


def error_markdown(records):
    rows = [r for r in records if r["kind"] == "error_vs_time"]
    if not rows:
        return ""
    lines = [
        "| scene | strategy | samples | seconds | relative RMSE (measured) | estimated | estimate / measured |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        estimate = r["estimated_error"]
        ratio = f"{estimate / r['relative_rmse']:.2f}" if estimate and r["relative_rmse"] > 0 else "n/a"
        shown = f"{estimate:.4f}" if estimate is not None else "n/a"
        lines.append(
            f"| {r['scene']} | {r['strategy']} | {r['samples']} | {r['seconds']:.3f} | {r['relative_rmse']:.4f} "
            f"| {shown} | {ratio} |"
        )
    return "\n".join(lines) + "\n"
