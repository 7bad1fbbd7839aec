"""The paper's Fig. 4 analog (`build.py bench --packet-sizes`): primary rays traced by each
tree with each packet size -- single rays, 2x2 SIMD packets, and bundles of 4x4, 8x8 and
16x16 rays -- over several views of a camera path, with Embree on the same rays.

Records (one per scene, view, tree and packet size):
  {"kind": "packet_size", "scene", "triangles", "view", "tree", "packet", "mode",
   "bundle_size", "rays", "seconds", "mrays_per_s", "box_tests_per_ray",
   "tri_tests_per_ray", "bundle_fallbacks", "bundles"}
`tree` is "bsp", "bvh" or "embree" (single rays only). Each view's rays are ordered in
blocks of the bundle size, so a bundle is a square block of pixels; single rays and 2x2
packets use the 8x8 order (their answers do not depend on it, and their speed hardly).
Both trees are built before anything is timed.
"""

import sys
import time

import numpy as np

import tandem_core
from tools.rays import camera_rays
from tools.scenes import load_scene
from tools.walkthrough import camera_path

# (label, mode, bundle side): the packet sizes of the paper's Fig. 4.
PACKET_SIZES = (
    ("single", "single", 8),
    ("2x2", "simd", 8),
    ("4x4", "bundle", 4),
    ("8x8", "bundle", 8),
    ("16x16", "bundle", 16),
)
TREES = ("bsp", "bvh")
# Beyond the paper: the BVH's wide packets (mode "wide": 16 rays per AVX-512 packet, 8
# with AVX2), on rays in 8x8 tiles, so a packet is a 16 x 1 (or 8 x 1) strip of 2x2 packets.
WIDE_TREES = ("bvh",)
# Views per scene: enough to show the spread between an open and a cluttered view, few
# enough that the full run stays in minutes.
VIEWS = 4


def _time(fn, repeat, threads=1):
    # One-thread calls trace on this thread: its CPU time, which other load does not inflate.
    clock = time.thread_time if threads == 1 else time.perf_counter
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def run_packet_sizes(name, args, records, oracle_factory):
    """Appends packet_size records for scene `name`. `oracle_factory(vertices, indices)`
    returns an object with .trace(RaySet) (Embree, one thread)."""
    try:
        spec, mesh = load_scene(name, args.scenes_dir)
    except FileNotFoundError as error:
        print(f"skipping packet sizes {name}: {error}", file=sys.stderr)
        return
    scene = tandem_core.Scene(mesh.vertices, mesh.indices)
    for tree in TREES:
        scene.tree_stats(tree)
    oracle = oracle_factory(mesh.vertices, mesh.indices)
    width, height = args.resolution
    base = {"kind": "packet_size", "scene": spec.name, "triangles": mesh.triangle_count, "threads": args.threads}
    for view_index, view in enumerate(camera_path(spec.view, args.packet_views)):
        rays_by_side = {side: camera_rays(view, width, height, tile=side) for side in (4, 8, 16)}
        rays = rays_by_side[8]
        seconds = _time(lambda r=rays: oracle.trace(r), args.repeat)
        records.append(
            base
            | {
                "view": view_index,
                "tree": "embree",
                "packet": "single",
                "mode": "single",
                "bundle_size": None,
                "rays": rays.count,
                "seconds": seconds,
                "mrays_per_s": rays.count / seconds * 1e-6,
                "box_tests_per_ray": None,
                "tri_tests_per_ray": None,
                "bundles": 0,
                "bundle_fallbacks": 0,
            }
        )
        wide = (f"wide {tandem_core.build_info()['wide_packet_width']}", "wide", 8)
        for tree in TREES:
            for label, mode, side in (*PACKET_SIZES, *([wide] if tree in WIDE_TREES else [])):
                r = rays_by_side[side]

                def call(r=r, tree=tree, mode=mode, side=side):
                    return scene.intersect(
                        r.origins, r.directions, tree=tree, mode=mode, threads=args.threads, bundle_size=side
                    )

                seconds = _time(call, args.repeat, args.threads)
                stats = scene.last_stats()
                records.append(
                    base
                    | {
                        "view": view_index,
                        "tree": tree,
                        "packet": label,
                        "mode": mode,
                        "bundle_size": side if mode == "bundle" else None,
                        "rays": r.count,
                        "seconds": seconds,
                        "mrays_per_s": r.count / seconds * 1e-6,
                        "box_tests_per_ray": stats["box_tests_per_ray"],
                        "tri_tests_per_ray": stats["tri_tests_per_ray"],
                        "bundles": stats["bundles"],
                        "bundle_fallbacks": stats["bundle_fallbacks"],
                    }
                )
    print(f"[bench] packet sizes {name}: {args.packet_views} views", file=sys.stderr)


def summarize(records):
    """Per scene, tree and packet size: mean, min and max Mrays/s over the views, the mean
    speedup over BSP single rays (per view, then averaged) and mean tests per ray."""
    rows = [r for r in records if r["kind"] == "packet_size"]
    out = []
    for key in dict.fromkeys((r["scene"], r["tree"], r["packet"]) for r in rows):
        mine = [r for r in rows if (r["scene"], r["tree"], r["packet"]) == key]
        speedups = []
        for r in mine:
            base = next(
                b
                for b in rows
                if (b["scene"], b["view"], b["tree"], b["packet"]) == (r["scene"], r["view"], "bsp", "single")
            )
            speedups.append(r["mrays_per_s"] / base["mrays_per_s"])
        speeds = [r["mrays_per_s"] for r in mine]

        def mean_of(field, mine=mine):
            values = [r[field] for r in mine if r[field] is not None]
            return float(np.mean(values)) if values else None

        out.append(
            {
                "scene": key[0],
                "tree": key[1],
                "packet": key[2],
                "views": len(mine),
                "mrays_per_s": float(np.mean(speeds)),
                "min": min(speeds),
                "max": max(speeds),
                "vs_bsp_single": float(np.mean(speedups)),
                "box_tests_per_ray": mean_of("box_tests_per_ray"),
                "tri_tests_per_ray": mean_of("tri_tests_per_ray"),
            }
        )
    return out


def packet_size_markdown(records):
    rows = summarize(records)
    if not rows:
        return ""
    lines = [
        "| scene | tree | packet | Mrays/s (mean) | min | max | vs BSP single | box tests/ray | tri tests/ray |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        box = f"{r['box_tests_per_ray']:.1f}" if r["box_tests_per_ray"] is not None else "n/a"
        tri = f"{r['tri_tests_per_ray']:.1f}" if r["tri_tests_per_ray"] is not None else "n/a"
        lines.append(
            f"| {r['scene']} | {r['tree']} | {r['packet']} | {r['mrays_per_s']:.2f} | {r['min']:.2f} | {r['max']:.2f} "
            f"| {r['vs_bsp_single']:.2f}x | {box} | {tri} |"
        )
    return "\n".join(lines) + "\n"
