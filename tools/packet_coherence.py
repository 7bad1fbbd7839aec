"""How much the BSP's 2x2 packets gain over single rays, against what perfectly coherent
packets would gain on the same rays (`build.py bench --packet-coherence`).

For each ray set (primary and AO rays of the benchmark, one thread), four traces, timed
in interleaved rounds (best of --repeat):
  - every ray as a single ray, and every ray in its 2x2 packet (the benchmark's figures);
  - each packet's first ray alone ("lead" rays, a quarter of the set), as single rays;
  - packets of four copies of that lead ray: the same path through the tree as the lead
    ray, with every lane active to the end, so a packet does exactly one ray's work in
    SIMD, through caches as warm as the lead rays' own.
From these:
  - copy_cost: the time of a packet of four copies over that of its lead ray alone, i.e.
    what one packet step (and leaf test) costs against one single-ray step;
  - ceiling: single-ray time per ray over copy-packet time per ray, i.e. the speedup of
    packets whose four rays share one path exactly (the best any 2x2 packet can do here);
  - speedup: the packets' actual gain on the ray set, below the ceiling by what
    divergence (lanes that part ways near the leaves) costs.

Ray sets: primary and AO rays, and five AO diagnostics (see RAY_TYPES): "ao-one-sample",
one direction sample per packet, "ao-one-origin", one origin per packet, "ao-shuffled",
the AO packets in a random order, "ao-random-rays", the AO rays in a random order, and
"ao-per-point", the paper's AO workload: 196 rays from each of fewer points, each packet
four neighbouring strata of one point's hemisphere.

Records: {"kind": "packet_coherence", "scene", "triangles", "ray_type", "tree": "bsp",
"rays", "lead_rays", "single_seconds", "simd_seconds", "lead_single_seconds",
"copies_simd_seconds", "speedup", "copy_cost", "ceiling", "box_tests_per_ray" (single rays:
the root box and one per split-plane step), "packet_box_tests_per_ray" (packets: a
packet's test counts once for its four rays), "copies_agree" (every lane of a copy packet
answered bit for bit as its lead ray alone), "copies_follow_lead" (the copy packets took
exactly the box tests of their lead rays alone: the same path), "isa"}.
"""

import sys
import time

import numpy as np

import tandem_core
from tools.scenes import load_scene

# Besides the benchmark's primary and AO rays, five AO diagnostics: one direction sample per
# packet (each lane's direction that sample in its own hit's frame: the most a renderer could
# correlate its packets' samples) and the AO rays with each packet's origins replaced by its
# first ray's, which show which spread parts the lanes; the AO packets in a random order,
# which shows what the tile order, where a ray follows its neighbour, gives single rays and
# packets; the AO rays in a random order, whose packets' lanes part at once, which shows
# what the packet kernel's parted steps cost against single rays in the same order; and the
# paper's AO rays (its section 4: about 200 per AO point), whose packets share one origin.
RAY_TYPES = ("primary", "ao", "ao-one-sample", "ao-one-origin", "ao-shuffled", "ao-random-rays", "ao-per-point")
LANES = 4  # a 2x2 packet


def _lead_and_copies(rays):
    """The first ray of every whole packet, and those rays each repeated LANES times."""
    lead = np.arange(0, rays.count - rays.count % LANES, LANES)
    return rays.take(lead), rays.take(np.repeat(lead, LANES))


def _repeat_answers(answers):
    """Each ray's answer LANES times, as the copy packets should give them."""
    if isinstance(answers, dict):
        return {key: np.repeat(value, LANES) for key, value in answers.items()}
    return np.repeat(answers, LANES)


def _same_answers(a, b):
    """Bit for bit: floats compared as their bits, so -0 differs from +0 and NaNs by payload."""
    if isinstance(a, dict):
        return all(np.array_equal(a[key].view(np.uint32), b[key].view(np.uint32)) for key in ("t", "prim", "u", "v"))
    return bool(np.array_equal(a, b))


def run_packet_coherence(name, args, records, build_ray_sets):
    try:
        spec, mesh = load_scene(name, args.scenes_dir)
    except FileNotFoundError as error:
        print(f"skipping {name}: {error}", file=sys.stderr)
        return
    scene = tandem_core.Scene(mesh.vertices, mesh.indices, build_threads=1)
    scene.tree_stats("bsp")  # built before anything is timed
    isa = tandem_core.build_info()["isa"]  # the kernels every call below runs
    for ray_type, rays in build_ray_sets(spec, mesh, scene, RAY_TYPES, *args.resolution).items():
        lead, copies = _lead_and_copies(rays)
        query = scene.intersect if rays.query == "intersect" else scene.occluded
        calls = {
            "single": (rays, "single"),
            "simd": (rays, "simd"),
            "lead_single": (lead, "single"),
            "copies_simd": (copies, "simd"),
        }
        best = dict.fromkeys(calls, float("inf"))
        box_tests, answers = {}, {}
        for _ in range(args.repeat):
            for key, (ray_set, mode) in calls.items():
                t0 = time.thread_time()
                answers[key] = query(
                    ray_set.origins, ray_set.directions, tmax=ray_set.tmax, tree="bsp", mode=mode, threads=1
                )
                best[key] = min(best[key], time.thread_time() - t0)
                box_tests[key] = scene.last_stats()["box_tests"]
        single_per_ray = best["single"] / rays.count
        # Every lane of a copy packet answers as its lead ray does alone, and the packets take
        # the box tests their lead rays take (a packet's count once): the same path.
        copies_agree = _same_answers(answers["copies_simd"], _repeat_answers(answers["lead_single"]))
        copies_follow_lead = box_tests["copies_simd"] == box_tests["lead_single"]
        if not (copies_agree and copies_follow_lead):
            print(
                f"packet coherence, {spec.name} {ray_type}: copy packets differ from their lead rays "
                f"(answers {'agree' if copies_agree else 'differ'}, box tests {box_tests['copies_simd']} "
                f"against {box_tests['lead_single']})",
                file=sys.stderr,
            )
        records.append(
            {
                "kind": "packet_coherence",
                "scene": spec.name,
                "triangles": mesh.triangle_count,
                "ray_type": ray_type,
                "tree": "bsp",
                "isa": isa,
                "rays": rays.count,
                "lead_rays": lead.count,
                "single_seconds": best["single"],
                "simd_seconds": best["simd"],
                "lead_single_seconds": best["lead_single"],
                "copies_simd_seconds": best["copies_simd"],
                "speedup": best["single"] / best["simd"],
                "copy_cost": best["copies_simd"] / best["lead_single"],
                "ceiling": single_per_ray / (best["copies_simd"] / copies.count),
                "box_tests_per_ray": box_tests["single"] / rays.count,
                "packet_box_tests_per_ray": box_tests["simd"] / rays.count,
                "copies_agree": copies_agree,
                "copies_follow_lead": copies_follow_lead,
            }
        )


def packet_coherence_markdown(records):
    rows = [r for r in records if r["kind"] == "packet_coherence"]
    if not rows:
        return ""
    lines = [
        "## BSP 2x2 packets against their coherence ceiling (one thread)",
        "",
        "copy cost: a packet of 4 copies of one ray against that ray alone; ceiling: the",
        "speedup over single rays of packets whose 4 rays share one path; speedup: the",
        "packets' actual gain. Box tests: the root box and one per split-plane step, per ray",
        "(a packet's counts once for its 4 rays).",
        "",
        "| scene | rays | isa | single Mrays/s | 2x2 Mrays/s | speedup | ceiling | copy cost "
        "| box tests/ray, single | box tests/ray, 2x2 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['ray_type']} | {r['isa']} | {r['rays'] / r['single_seconds'] / 1e6:.2f} | "
            f"{r['rays'] / r['simd_seconds'] / 1e6:.2f} | {r['speedup']:.2f}x | {r['ceiling']:.2f}x | "
            f"{r['copy_cost']:.2f}x | {r['box_tests_per_ray']:.2f} | {r['packet_box_tests_per_ray']:.2f} |"
        )
    return "\n".join(lines) + "\n"
