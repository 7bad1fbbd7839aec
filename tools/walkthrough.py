"""The walkthrough benchmark (`build.py bench --walkthrough`): renders a camera path
through each scene with the native renderer, once per strategy, and reports per ray
type the rays traced, the trace seconds and Mrays/s: the paper's Table 1 and Figs. 8-10.

The setup follows the paper's: reflective materials added to the scene (some material
groups become mirrors, some glass, the largest one a partial mirror), two point lights,
one level of reflection/refraction, AO on every other view. Both trees are built before
any view is timed, so every strategy renders with the same, already built trees; the
build records give their cost apart. Seconds are CPU time (the renderer's per-ray-type
trace seconds are its worker threads' CPU time; "all" is the process's over the renders),
so the rates are per thread and not inflated by other load on the machine.
"""

import math
import time
from dataclasses import dataclass

import numpy as np

import tandem_core
from tools.rays import View, _basis
from tools.scenes import load_scene, point_lights

STRATEGIES = ("bsp", "bvh", "coupled")
RAY_TYPES = ("primary", "shadow", "secondary", "ao", "gi")
VIEWS = 8
# AO on every other view, 4 rays per shading point reaching a tenth of the diagonal.
AO_SAMPLES = 4
AO_DISTANCE_FRACTION = 0.1
# Floors of the large scene: conference stacked 8 times is 2.65M triangles, the size
# class of the paper's Soda Hall.
LARGE_SCENE_FLOORS = 8
LARGE_SCENE = "conference-8floors"
WALKTHROUGH_SCENES = ("conference", "sibenik", LARGE_SCENE)


@dataclass
class WalkthroughScene:
    name: str
    vertices: np.ndarray
    indices: np.ndarray
    material_of_triangle: np.ndarray
    view: View
    light: tuple


def _group_areas(vertices, indices, groups, count):
    p = vertices[indices.astype(np.int64)]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return np.bincount(groups, weights=area, minlength=count)


def material_table(vertices, indices, groups, count):
    """RenderJob material arrays for `count` OBJ material groups: every 5th group (from
    the 2nd) a mirror, every 7th (from the 4th) glass, the largest-area group (usually the
    floor) a partial mirror, the rest diffuse in muted colours."""
    rng = np.random.default_rng(11)
    base = rng.uniform(0.35, 0.8, (count, 3)).astype(np.float32)
    metallic = np.zeros(count, np.float32)
    transmission = np.zeros(count, np.float32)
    ior = np.full(count, 1.5, np.float32)
    metallic[1::5] = 1.0
    base[1::5] = 0.9
    transmission[3::7] = 1.0
    base[3::7] = 0.95
    largest = int(np.argmax(_group_areas(vertices, indices, groups, count)))
    metallic[largest], transmission[largest] = 0.3, 0.0
    return {
        "base_colors": base,
        "metallic": metallic,
        "transmission": transmission,
        "ior": ior,
        "emission": np.zeros((count, 3), np.float32),
    }


def load_walkthrough_scene(name, scenes_dir=None):
    if name == LARGE_SCENE:
        spec, mesh = load_scene("conference", scenes_dir)
        height = float(mesh.vertices[:, 1].max() - mesh.vertices[:, 1].min())
        # Floors a little apart so no two copies share a plane.
        step = np.array([0.0, 1.01 * height, 0.0], np.float32)
        vertices = np.concatenate([mesh.vertices + k * step for k in range(LARGE_SCENE_FLOORS)])
        n = len(mesh.vertices)
        indices = np.concatenate([mesh.indices + k * n for k in range(LARGE_SCENE_FLOORS)]).astype(np.uint32)
        groups = np.tile(mesh.material, LARGE_SCENE_FLOORS)
        return WalkthroughScene(name, vertices, indices, groups, spec.view, spec.light), len(mesh.material_names)
    spec, mesh = load_scene(name, scenes_dir)
    return WalkthroughScene(name, mesh.vertices, mesh.indices, mesh.material, spec.view, spec.light), len(
        mesh.material_names
    )


def camera_path(view, views=VIEWS):
    """`views` views walking 30 % of the way toward the target while panning +-25 degrees."""
    eye0 = np.asarray(view.eye, np.float64)
    target = np.asarray(view.target, np.float64)
    up = np.asarray(view.up, np.float64) / np.linalg.norm(view.up)
    path = []
    for k in range(views):
        t = k / max(views - 1, 1)
        eye = eye0 + (target - eye0) * 0.3 * t
        forward = target - eye
        angle = math.radians(25.0) * math.sin(2.0 * math.pi * t)
        # Rodrigues' rotation of the view direction about the up axis.
        forward = (
            forward * math.cos(angle)
            + np.cross(up, forward) * math.sin(angle)
            + up * np.dot(up, forward) * (1 - math.cos(angle))
        )
        path.append(View(tuple(eye), tuple(eye + forward), view.up, view.vertical_fov_degrees))
    return path


def camera_dict(view, width, height):
    eye, forward, right, up = _basis(view)
    half_h = math.tan(math.radians(view.vertical_fov_degrees) / 2)
    half_w = half_h * width / height
    return {
        "position": eye.astype(np.float32),
        "right": right.astype(np.float32),
        "up": up.astype(np.float32),
        "back": (-forward).astype(np.float32),
        "window": np.array([-half_w, half_w, -half_h, half_h], np.float32),
    }


def lights(scene):
    """The scene's light and a second one mirrored through the centre (same height), at
    half power; watts that give a mid-grey on a white wall a third of the diagonal away."""
    lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
    center, diagonal = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    first = np.asarray(scene.light, np.float32)
    up_axis = int(np.argmax(np.abs(scene.view.up)))
    second = 2 * center - first
    second[up_axis] = first[up_axis]
    watts = 0.5 * 4 * math.pi**2 * (diagonal / 3) ** 2 / 0.8
    intensity = watts / (4 * math.pi)
    positions = np.array([first, second], np.float32)
    intensities = np.array([[intensity] * 3, [0.5 * intensity] * 3], np.float32)
    return positions, intensities, diagonal


def run_walkthrough(name, args, records):
    """Appends one build record per tree and one walkthrough record per strategy and ray type."""
    try:
        scene, groups = load_walkthrough_scene(name, args.scenes_dir)
    except FileNotFoundError as error:
        print(f"skipping walkthrough {name}: {error}")
        return
    # One-thread builds, like the rest of the bench's build records.
    native = tandem_core.Scene(scene.vertices, scene.indices, build_threads=1)
    triangles = native.triangle_count
    for tree in ("bvh", "bsp"):
        records.append({"kind": "build", "scene": name, "triangles": triangles, **native.tree_stats(tree)})
    materials = material_table(scene.vertices, scene.indices, scene.material_of_triangle, groups)
    positions, intensities, diagonal = lights(scene)
    width, height = args.walkthrough_resolution
    path = camera_path(scene.view, args.views)
    for strategy in STRATEGIES:
        totals = {t: [0, 0.0] for t in RAY_TYPES}
        cpu = 0.0
        for k, view in enumerate(path):
            job = tandem_core.RenderJob(
                native,
                width=width,
                height=height,
                camera=camera_dict(view, width, height),
                triangle_material=scene.material_of_triangle.astype(np.uint32),
                lights=point_lights(positions, intensities),
                world_color=np.array([0.05, 0.05, 0.06], np.float32),
                samples=1,
                seed=k,
                threads=args.threads,
                strategy=strategy,
                max_depth=1,
                ao_samples=AO_SAMPLES if k % 2 == 1 else 0,
                ao_distance=AO_DISTANCE_FRACTION * diagonal,
                **materials,
            )
            # CPU time of the whole process: the render's worker threads (and this thread's
            # polling, which mostly sleeps), so the rate is per thread and the machine's
            # other load does not inflate it.
            t0 = time.process_time()
            job.start()
            while not job.stats()["finished"]:
                job.wait_tiles(0.05)
            job.join()
            cpu += time.process_time() - t0
            stats = job.stats()
            if stats["error"]:
                raise RuntimeError(f"walkthrough {name}/{strategy}: {stats['error']}")
            for ray_type, t in stats["ray_types"].items():
                totals[ray_type][0] += t["rays"]
                totals[ray_type][1] += t["seconds"]
        all_rays = sum(r for r, _ in totals.values())
        for ray_type, (rays, seconds) in [("all", (all_rays, cpu)), *totals.items()]:
            if rays == 0:
                continue
            records.append(
                {
                    "kind": "walkthrough",
                    "scene": name,
                    "triangles": triangles,
                    "strategy": strategy,
                    "ray_type": ray_type,
                    "views": len(path),
                    "rays": rays,
                    "seconds": seconds,
                    "mrays_per_s": rays / seconds * 1e-6 if seconds > 0 else None,
                    "threads": args.threads,
                    "resolution": f"{width}x{height}",
                }
            )
        print(f"[bench] walkthrough {name} {strategy}: {cpu:.1f} CPU s for {len(path)} views")


def walkthrough_markdown(records):
    rows = [r for r in records if r["kind"] == "walkthrough"]
    if not rows:
        return ""
    lines = [
        "| scene | triangles | ray type | rays (M) | bsp Mrays/s | bvh Mrays/s | coupled Mrays/s "
        "| bvh vs bsp | coupled vs bsp | coupled vs best |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    keys = dict.fromkeys((r["scene"], r["ray_type"]) for r in rows)
    for scene, ray_type in keys:
        by = {r["strategy"]: r for r in rows if r["scene"] == scene and r["ray_type"] == ray_type}
        if not all(s in by for s in STRATEGIES):
            continue
        speed = {s: by[s]["mrays_per_s"] for s in STRATEGIES}
        best = max(speed["bsp"], speed["bvh"])
        lines.append(
            f"| {scene} | {by['bsp']['triangles']:,} | {ray_type} | {by['coupled']['rays'] / 1e6:.2f} "
            f"| {speed['bsp']:.2f} | {speed['bvh']:.2f} | {speed['coupled']:.2f} "
            f"| {speed['bvh'] / speed['bsp']:.2f}x | {speed['coupled'] / speed['bsp']:.2f}x "
            f"| {speed['coupled'] / best:.2f}x |"
        )
    return "\n".join(lines) + "\n"
