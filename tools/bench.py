"""`build.py bench`: traces the same deterministic ray sets through Tandem's trees and
through Embree (embreex, one thread: tree "embree" is its robust scene, the oracle and
"vs embree" anchor; "embree-fast" its default, non-watertight one) and writes one JSON
record per measurement, plus a Markdown summary.

Records (a JSON list):
  {"kind": "trace", "scene", "triangles", "ray_type", "tree", "mode", "threads", "rays",
   "seconds", "wall_seconds", "mrays_per_s", "box_tests_per_ray", "tri_tests_per_ray",
   "agree_vs_embree", "probe_speedup" (threaded Tandem records of a run with several
   thread counts)}
  {"kind": "build", "scene", "tree", "seconds" (CPU time with one thread, as traces), "wall_seconds",
   "build_threads", "bytes", "nodes", "tri_refs", "max_depth", ...}
  {"kind": "machine", ...} once per run.
  {"kind": "walkthrough", "scene", "triangles", "strategy", "ray_type", "views", "rays",
   "seconds", "mrays_per_s", ...} with --walkthrough (see tools/walkthrough.py); ray_type
   "all" counts every ray over the renders' CPU time, the others their trace time.
  {"kind": "error_vs_time", "scene", "strategy", "samples", "seconds", "rmse", "relmse",
   "relative_rmse", "estimated_error"} with --error-vs-time (see tools/convergence.py);
   with --cycles also Tandem and Cycles in Blender (strategy "tandem"/"cycles", see
   tools/cycles_compare.py).
  {"kind": "packet_size", ...} with --packet-sizes (the paper's Fig. 4, see
   tools/packet_sizes.py).
  {"kind": "packet_coherence", ...} with --packet-coherence (the BSP's 2x2 packets against
   packets of 4 copies of one ray, their coherence ceiling; see tools/packet_coherence.py).
PNG plots of the packet sizes, the walkthrough and of error against time go next to the JSON.
`agree_vs_embree_with_ties` also counts a different primitive hit at the same distance
(coincident duplicate triangles) as agreeing. Seconds are one call on arrays already in
memory (ray generation is not timed), the best of --repeat calls: the calling thread's CPU
time for one-thread calls (Embree, and Tandem with one thread: both trace on the calling
thread; the machine's other load does not inflate it), wall time for more threads
("clock" in each trace record); "wall_seconds" is the best wall time of the same calls
(the same as "seconds" for threaded ones): speedups over one thread ("vs 1 thread") divide wall time by
wall time, since CPU time leaves out the moments the machine takes the core away, and a
ratio of wall time to CPU time would charge those to the threaded call alone. With more
than one thread count, each ray set's rounds also time tandem_core.parallel_probe, integer
work that shares no memory between threads: "probe_speedup" in a threaded record is the
speedup that work showed in the same rounds (fastest call against fastest call, like the
traces'), a reference for what the machine gave at those moments, noisy by about 0.1 and
not a bound (the probe is limited by the multiplier, traces by memory latency). Build
seconds are one build, or the fastest of --build-repeat, timed the same way.
"""

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from embreex import rtcore_scene  # noqa: E402
from embreex.mesh_construction import TriangleMesh  # noqa: E402

import tandem_core  # noqa: E402
from tools.convergence import error_markdown, run_error_vs_time  # noqa: E402
from tools.cycles_compare import cycles_markdown  # noqa: E402
from tools.packet_coherence import packet_coherence_markdown, run_packet_coherence  # noqa: E402
from tools.packet_sizes import VIEWS as PACKET_VIEWS  # noqa: E402
from tools.packet_sizes import packet_size_markdown, run_packet_sizes  # noqa: E402
from tools.plots import error_vs_time_plot, packet_size_plot, walkthrough_plot  # noqa: E402
from tools.rays import (  # noqa: E402
    ao_rays,
    ao_rays_per_point,
    camera_rays,
    one_origin_per_packet,
    packets_in_random_order,
    rays_in_random_order,
    reflection_rays,
    shadow_rays,
    surface_hits,
)
from tools.scenes import SCENES, load_scene  # noqa: E402
from tools.walkthrough import WALKTHROUGH_SCENES, run_walkthrough, walkthrough_markdown  # noqa: E402

RAY_TYPES = ("primary", "shadow", "secondary", "ao")
TANDEM_TREES = ("bvh", "bsp", "coupled")
TANDEM_MODES = ("single", "simd", "bundle", "wide")
# The ISA's wide packets (8 or 16 rays) exist for the BVH only.
WIDE_TREES = ("bvh",)
# AO rays reach 10 % of the scene diagonal: local occlusion, as in the paper's AO setup.
AO_LENGTH_FRACTION = 0.1


class EmbreeOracle:
    """embreex with a robust scene (the oracle and the anchor: watertight like Tandem), or
    with a fast one (robust=False: Embree's default, not watertight); one thread (embreex
    traces ray by ray)."""

    def __init__(self, vertices, indices, robust=True):
        t0 = time.perf_counter()
        self.scene = rtcore_scene.EmbreeScene(robust=robust)
        TriangleMesh(self.scene, vertices.astype(np.float32), indices.astype(np.int32))
        # The build happens at commit, which embreex does on the first query.
        self.scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32), query="OCCLUDED")
        self.build_seconds = time.perf_counter() - t0

    def trace(self, rays):
        if rays.query == "intersect":
            out = self.scene.run(rays.origins, rays.directions, dists=rays.tmax.copy(), output=1)
            prim = out["primID"].astype(np.int32)
            t = np.where(prim >= 0, out["tfar"], np.inf).astype(np.float32)
            return {"prim": prim, "t": t}
        return self.scene.run(rays.origins, rays.directions, dists=rays.tmax.copy(), query="OCCLUDED") != -1


# Two hits at the same distance to within this relative tolerance are the same surface
# point: where a scene has coincident duplicate triangles (sibenik does), either id is right.
TIE_TOLERANCE = 1e-5


def agreement(result, reference, query):
    """(strict, with_ties): fraction of rays with the same hit/miss and primitive as Embree,
    and the same where a different primitive hit at the same distance counts as a tie."""
    if query != "intersect":
        same = float(np.mean(result == reference))
        return same, same
    same_prim = result["prim"] == reference["prim"]
    both_hit = (result["prim"] >= 0) & (reference["prim"] >= 0)
    with np.errstate(invalid="ignore"):
        close = np.abs(result["t"] - reference["t"]) <= TIE_TOLERANCE * np.abs(reference["t"])
    return float(np.mean(same_prim)), float(np.mean(same_prim | (both_hit & close)))


def clock_for(threads):
    """One-thread calls (Embree's, and Tandem's with threads=1, which trace on the calling
    thread) are timed by that thread's CPU time, which the machine's other load does not
    inflate; several threads need wall time."""
    return (time.thread_time, "thread cpu") if threads == 1 else (time.perf_counter, "wall")


def machine_record():
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        commit = ""
    return {
        "kind": "machine",
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "tandem_core": tandem_core.__version__,
        **tandem_core.build_info(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "commit": commit,
    }


def build_ray_sets(spec, mesh, tandem_scene, ray_types, width, height):
    primary = camera_rays(spec.view, width, height)
    sets = {"primary": primary}
    if set(ray_types) - {"primary"}:  # every other set starts at the primary hits
        hits = tandem_scene.intersect(primary.origins, primary.directions, threads=0)
        surface = surface_hits(mesh.vertices, mesh.indices, primary, hits)
        diagonal = float(np.linalg.norm(mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)))
        ao_length = AO_LENGTH_FRACTION * diagonal
        sets["shadow"] = shadow_rays(surface, spec.light)
        sets["secondary"] = reflection_rays(surface)
        sets["ao"] = ao_rays(surface, ao_length)
        # Diagnostics of the AO packets' coherence (--packet-coherence): the AO rays with one
        # direction sample per packet, with one origin per packet, their packets in a random
        # order, the rays themselves in a random order, and the paper's AO workload (many
        # rays from each of fewer points).
        if "ao-one-sample" in ray_types:
            sets["ao-one-sample"] = ao_rays(surface, ao_length, cell_size=0.0)
        if "ao-one-origin" in ray_types:
            sets["ao-one-origin"] = one_origin_per_packet(sets["ao"])
        if "ao-shuffled" in ray_types:
            sets["ao-shuffled"] = packets_in_random_order(sets["ao"])
        if "ao-random-rays" in ray_types:
            sets["ao-random-rays"] = rays_in_random_order(sets["ao"])
        if "ao-per-point" in ray_types:
            sets["ao-per-point"] = ao_rays_per_point(surface, ao_length)
    return {name: sets[name] for name in ray_types}


def bench_scene(name, args, records):
    try:
        spec, mesh = load_scene(name, args.scenes_dir)
    except FileNotFoundError as error:
        print(f"skipping {name}: {error}", file=sys.stderr)
        return
    triangles = mesh.triangle_count
    # The traced trees are built on one thread; the other --threads counts rebuild them
    # in scenes of their own, for the build records only (the trees are the same).
    scene = tandem_core.Scene(mesh.vertices, mesh.indices, build_threads=1)
    # "coupled" uses both trees.
    built = ("bvh", "bsp") if "coupled" in args.tandem_trees else args.tandem_trees
    for threads in sorted(set(args.thread_counts) | {1}):
        builder = scene if threads == 1 else tandem_core.Scene(mesh.vertices, mesh.indices, build_threads=threads)
        clock, clock_name = clock_for(threads)  # a one-thread build runs on this thread
        for tree in dict.fromkeys(t for t in built if t != "coupled"):
            t0 = clock()
            stats = builder.tree_stats(tree)
            seconds = clock() - t0
            if stats["build_threads"] != threads:
                continue  # this tree's builder does not take that many threads
            wall = stats["seconds"]
            # Later builds of the same mesh in fresh scenes: the same tree, the fastest time.
            for _ in range(args.build_repeat - 1):
                again = tandem_core.Scene(mesh.vertices, mesh.indices, build_threads=threads)
                t0 = clock()
                wall = min(wall, again.tree_stats(tree)["seconds"])
                seconds = min(seconds, clock() - t0)
            record = {"kind": "build", "scene": spec.name, "triangles": triangles, **stats}
            records.append(record | {"seconds": seconds, "wall_seconds": wall, "clock": clock_name})
    oracle = EmbreeOracle(mesh.vertices, mesh.indices)
    records.append(
        {
            "kind": "build",
            "scene": spec.name,
            "triangles": triangles,
            "tree": "embree",
            "seconds": oracle.build_seconds,
            "build_threads": 1,
            "bytes": None,
            "nodes": None,
            "tri_refs": None,
            "max_depth": None,
        }
    )
    fast = EmbreeOracle(mesh.vertices, mesh.indices, robust=False) if "embree" in args.trees else None
    ray_sets = build_ray_sets(spec, mesh, scene, args.rays, *args.resolution)
    for ray_type, rays in ray_sets.items():
        records.extend(measure_ray_set(spec.name, triangles, ray_type, rays, scene, oracle, fast, args))


class Measurement:
    """One traced configuration of a ray set: its call, its clock, its best time, and its
    agreement with the reference (taken from its first call, whose answers are then
    dropped: every call returns the same ones)."""

    def __init__(self, fn, threads, isa=None):
        self.fn, self.isa, self.best, self.stats, self.agree = fn, isa, float("inf"), None, None
        self.clock = clock_for(threads)[0]
        self.best_wall = float("inf")  # the same calls' best wall time (speedups compare wall with wall)

    def run(self, scene, reference, query):
        if self.isa:
            tandem_core.use_isa(self.isa)
        wall0, t0 = time.perf_counter(), self.clock()
        value = self.fn()
        seconds = self.clock() - t0
        self.best_wall = min(self.best_wall, time.perf_counter() - wall0)
        if self.agree is None:
            self.agree = agreement(value, reference, query) if reference is not None else (1.0, 1.0)
        if seconds < self.best:
            self.best = seconds
            self.stats = scene.last_stats() if self.isa else None
        return value


def measure_ray_set(scene_name, triangles, ray_type, rays, scene, oracle, fast, args):
    """Trace records of one ray set: Embree (robust, and fast if asked) and every Tandem
    configuration, timed in interleaved rounds (each round calls every configuration once;
    each keeps its best), so a change in the machine's load over the run hits all of them
    alike and the ratios within the run stay fair."""
    query = scene.intersect if rays.query == "intersect" else scene.occluded
    robust = Measurement(lambda: oracle.trace(rays), 1)
    embree_fast = Measurement(lambda: fast.trace(rays), 1) if "embree" in args.trees else None
    tandem = []
    for isa in args.isas:
        tandem_core.use_isa(isa)  # the coupled route depends on the ISA's packet width
        for threads in args.thread_counts:
            for tree, mode, label in tandem_routes(args, ray_type):

                def call(t=tree, m=mode, n=threads):
                    return query(rays.origins, rays.directions, tmax=rays.tmax, tree=t, mode=m, threads=n)

                tandem.append(((isa, threads, tree, mode, label), Measurement(call, threads, isa)))
    # The speedup of work that shares no memory, in the same rounds (tandem_core.parallel_probe).
    probe_threads = sorted({1, *args.thread_counts}) if max(args.thread_counts) > 1 else []
    probes = {n: Measurement(lambda n=n: tandem_core.parallel_probe(n), n) for n in probe_threads}
    reference = robust.run(scene, None, rays.query)  # the first round's reference answers
    others = [*([embree_fast] if embree_fast else []), *(m for _, m in tandem)]
    for round_index in range(args.repeat):
        if round_index:
            robust.run(scene, reference, rays.query)
        for measurement in others:
            measurement.run(scene, reference, rays.query)
        for probe in probes.values():
            probe.run(scene, None, rays.query)
    probe_speedup = {n: n * probes[1].best_wall / probes[n].best_wall for n in probe_threads}
    tandem_core.use_isa("auto")
    out = []
    if embree_fast:
        for label, m in (("embree", robust), ("embree-fast", embree_fast)):
            record = trace_record(scene_name, triangles, ray_type, label, "single", 1, rays, m.best, None, m.agree)
            out.append(record | {"wall_seconds": m.best_wall})
    for (isa, threads, tree, mode, label), m in tandem:
        record = trace_record(scene_name, triangles, ray_type, label, mode, threads, rays, m.best, m.stats, m.agree)
        record |= {"isa": isa, "route": f"{tree} {mode}", "wall_seconds": m.best_wall}
        if threads > 1:
            record["probe_speedup"] = probe_speedup[threads]
        out.append(record)
    return out


# The coupled renderer's route per ray type (tandem_core.route, the paper's Fig. 5): shadow
# rays from primary hits come in coherent bundles; the benchmark's reflection rays are
# taken as incoherent, as the dispatcher treats every bundle that does not hit one
# homogeneous surface.
COHERENT_RAY_SETS = {"primary": True, "shadow": True, "secondary": False, "ao": False}


def tandem_routes(args, ray_type):
    """(tree, mode, record tree) of each Tandem measurement of a ray set: every tree and
    mode asked for, and with --trees coupled the one route the coupled dispatcher takes."""
    routes = [
        (tree, mode, tree)
        for tree in args.tandem_trees
        if tree != "coupled"
        for mode in args.modes
        if mode != "wide" or tree in WIDE_TREES
    ]
    if "coupled" in args.trees:
        tree, mode = tandem_core.route("coupled", ray_type, COHERENT_RAY_SETS[ray_type])
        routes.append((tree, mode, "coupled"))
    return routes


def trace_record(scene, triangles, ray_type, tree, mode, threads, rays, seconds, stats, agree):
    isa = stats["isa"] if stats else None
    return {
        "isa": isa,
        "kind": "trace",
        "scene": scene,
        "triangles": triangles,
        "ray_type": ray_type,
        "tree": tree,
        "mode": mode,
        "threads": threads,
        "clock": clock_for(threads)[1],
        "rays": rays.count,
        "seconds": seconds,
        "mrays_per_s": rays.count / seconds * 1e-6 if seconds > 0 else None,
        "box_tests_per_ray": stats["box_tests_per_ray"] if stats else None,
        "tri_tests_per_ray": stats["tri_tests_per_ray"] if stats else None,
        "bundle_fallbacks": stats["bundle_fallbacks"] if stats else None,
        "bundles": stats["bundles"] if stats else None,
        "agree_vs_embree": agree[0],
        "agree_vs_embree_with_ties": agree[1],
    }


def markdown(records):
    lines = []
    machine = next((r for r in records if r["kind"] == "machine"), None)
    if machine:
        lines.append(
            f"Machine: {machine['cpu']}, {machine['cores']} cores; {machine.get('compiler', '?')}, "
            f"{machine.get('simd', '?')}; Tandem threads {machine.get('threads', 1)}; commit {machine['commit']}; "
            f"{machine['date']}\n"
        )
    lines.append(
        "| scene | triangles | tree | build threads | build s | MB | bytes / tri | nodes (K) | tri refs (K) "
        "| max depth | mean leaf depth | tris / non-empty leaf | SAH cost |"
    )
    lines.append("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")

    def number(r, key, fmt):
        return fmt.format(r[key]) if r.get(key) is not None else "n/a"

    for r in (r for r in records if r["kind"] == "build"):
        mb = f"{r['bytes'] / 2**20:.1f}" if r.get("bytes") else "n/a"
        per_tri = f"{r['bytes'] / r['triangles']:.0f}" if r.get("bytes") and r.get("triangles") else "n/a"
        nodes = f"{r['nodes'] / 1000:,.0f}" if r.get("nodes") else "n/a"
        refs = f"{r['tri_refs'] / 1000:,.0f}" if r.get("tri_refs") else "n/a"
        lines.append(
            f"| {r['scene']} | {r['triangles']:,} | {r['tree']} | {r.get('build_threads', 1)} | {r['seconds']:.3f} "
            f"| {mb} | {per_tri} "
            f"| {nodes} | {refs} "
            f"| {number(r, 'max_depth', '{}')} | {number(r, 'mean_leaf_depth', '{:.1f}')} "
            f"| {number(r, 'mean_tris_per_leaf', '{:.2f}')} | {number(r, 'sah_cost', '{:.1f}')} |"
        )
    lines.append("")
    lines.append(
        "| scene | rays | tree | mode | isa | threads | Mrays/s | vs single | vs embree | box tests/ray "
        "| tri tests/ray | bundles fallen back | agree | agree (ties) |"
    )
    lines.append("|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    traces = [r for r in records if r["kind"] == "trace"]
    for r in traces:
        embree = _embree_of(traces, r)
        ratio = f"{r['mrays_per_s'] / embree['mrays_per_s']:.2f}x" if embree else "n/a"
        single = next(
            (
                e
                for e in traces
                if (e["tree"], e["mode"], e["scene"], e["ray_type"], e["threads"], e.get("isa"))
                == (r["tree"], "single", r["scene"], r["ray_type"], r["threads"], r.get("isa"))
            ),
            None,
        )
        vs_single = (
            f"{r['mrays_per_s'] / single['mrays_per_s']:.2f}x" if single and not r["tree"].startswith("embree") else ""
        )
        fallen = f"{r['bundle_fallbacks']:,} / {r['bundles']:,}" if r.get("bundles") else ""
        box = f"{r['box_tests_per_ray']:.1f}" if r["box_tests_per_ray"] is not None else "n/a"
        tri = f"{r['tri_tests_per_ray']:.1f}" if r["tri_tests_per_ray"] is not None else "n/a"
        lines.append(
            f"| {r['scene']} | {r['ray_type']} | {r['tree']} | {r['mode']} | {r.get('isa') or ''} | {r['threads']} | "
            f"{r['mrays_per_s']:.2f} | {vs_single} | {ratio} | {box} | {tri} | {fallen} | {r['agree_vs_embree']:.5f} "
            f"| {r['agree_vs_embree_with_ties']:.5f} |"
        )
    lines += ["", *coupled_markdown(traces), "", *isa_markdown(traces)]
    return "\n".join(lines) + "\n"


def _embree_of(traces, r):
    """The robust Embree record of r's scene and ray type (one thread)."""
    return next(
        (e for e in traces if e["tree"] == "embree" and (e["scene"], e["ray_type"]) == (r["scene"], r["ray_type"])),
        None,
    )


def coupled_markdown(traces):
    """The coupled dispatcher's route per ray type against Embree, per ISA and thread count,
    with the speedup over one thread (issue: wide SIMD, all cores, ahead of Embree)."""
    rows = [r for r in traces if r["tree"] == "coupled"]
    if not rows:
        return []
    lines = [
        "| scene | rays | route | isa | threads | Mrays/s | vs embree (1 thread) | vs 1 thread "
        "| vs 1 thread's CPU time | independent work |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        embree = _embree_of(traces, r)
        one = next(
            (
                e
                for e in rows
                if (e["scene"], e["ray_type"], e.get("isa"), e["threads"])
                == (r["scene"], r["ray_type"], r.get("isa"), 1)
            ),
            None,
        )
        vs_embree = "n/a"
        if embree:
            # A threaded row is wall time: against Embree's wall time too.
            embree_seconds = embree["seconds"] if r["threads"] == 1 else embree["wall_seconds"]
            vs_embree = f"{embree_seconds / r['seconds']:.2f}x"
        scaling = cpu_scaling = ""
        probe = f"{r['probe_speedup']:.2f}x" if "probe_speedup" in r else ""
        if one and r["threads"] != 1:
            # Wall time against wall time; the ratio to the one-thread call's CPU time as well.
            scaling = f"{one['wall_seconds'] / r['wall_seconds']:.2f}x"
            cpu_scaling = f"{r['mrays_per_s'] / one['mrays_per_s']:.2f}x"
        lines.append(
            f"| {r['scene']} | {r['ray_type']} | {r['route']} | {r.get('isa')} | {r['threads']} | "
            f"{r['mrays_per_s']:.2f} | {vs_embree} | {scaling} | {cpu_scaling} | {probe} |"
        )
    return lines


def isa_markdown(traces):
    """Mrays/s of every Tandem measurement per ISA, and each ISA against the first."""
    isas = list(dict.fromkeys(r.get("isa") for r in traces if r.get("isa")))
    if len(isas) < 2:
        return []
    header = " | ".join(f"{isa} Mrays/s" for isa in isas)
    ratios = " | ".join(f"{isa} vs {isas[0]}" for isa in isas[1:])
    lines = [
        f"| scene | rays | tree | mode | threads | {header} | {ratios} |",
        "|---|---|---|---|---:|" + "---:|" * (2 * len(isas) - 1),
    ]
    keys = dict.fromkeys(
        (r["scene"], r["ray_type"], r["tree"], r["mode"], r["threads"]) for r in traces if r.get("isa")
    )
    for key in keys:
        by = {
            r["isa"]: r["mrays_per_s"]
            for r in traces
            if r.get("isa") and (r["scene"], r["ray_type"], r["tree"], r["mode"], r["threads"]) == key
        }
        if len(by) != len(isas):
            continue
        speeds = " | ".join(f"{by[isa]:.2f}" for isa in isas)
        rel = " | ".join(f"{by[isa] / by[isas[0]]:.2f}x" for isa in isas[1:])
        lines.append(f"| {' | '.join(str(k) for k in key)} | {speeds} | {rel} |")
    return lines


def parse_list(allowed):
    def parse(text):
        items = [t.strip() for t in text.split(",") if t.strip()]
        bad = [t for t in items if t not in allowed]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"choose from {', '.join(allowed)}; got '{text}'")
        return items

    return parse


def parse_counts(text):
    try:
        counts = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected thread counts like 1,2; got '{text}'") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError("thread counts must be at least 1")
    return counts


def parse_positive(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError("must be at least 1")
    return value


def parse_resolution(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must look like 1024x1024, got '{text}'") from None
    return w, h


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="build.py bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--scene",
        action="append",
        dest="scenes",
        help=f"built-in name ({', '.join(SCENES)}) or .obj path; repeatable (default: all built-ins)",
    )
    parser.add_argument("--rays", type=parse_list(RAY_TYPES), default=list(RAY_TYPES))
    parser.add_argument(
        "--trees",
        type=parse_list((*TANDEM_TREES, "embree")),
        default=["bsp", "bvh", "embree"],
        help="bsp, bvh, coupled (each ray type on the coupled dispatcher's route), embree",
    )
    parser.add_argument("--modes", type=parse_list(TANDEM_MODES), default=list(TANDEM_MODES))
    parser.add_argument(
        "--threads",
        type=parse_counts,
        default=[1],
        help="threads for Tandem's trees, a comma list (e.g. 1,2); Embree always 1",
    )
    parser.add_argument(
        "--isa",
        default=None,
        help="trace kernels, a comma list or 'all' supported (default: the one in use, see TANDEM_ISA)",
    )
    parser.add_argument("--resolution", type=parse_resolution, default=None, help="WxH (default 1024x1024)")
    parser.add_argument("--repeat", type=int, default=None, help="calls per measurement; the best is kept")
    parser.add_argument(
        "--build-repeat",
        type=parse_positive,
        default=1,
        help="builds per Tandem tree and scene; the fastest is reported",
    )
    parser.add_argument("--json", default=str(ROOT / "results" / "bench.json"))
    parser.add_argument("--scenes-dir", default=None)
    parser.add_argument("--quick", action="store_true", help="256x256 rays and one call per measurement")
    parser.add_argument(
        "--walkthrough", action="store_true", help="also render camera paths per strategy (the paper's Table 1)"
    )
    parser.add_argument(
        "--walkthrough-scene",
        action="append",
        dest="walkthrough_scenes",
        help=f"walkthrough scene; repeatable (default: {', '.join(WALKTHROUGH_SCENES)})",
    )
    parser.add_argument("--views", type=int, default=8, help="views per walkthrough (default 8)")
    parser.add_argument(
        "--walkthrough-resolution", type=parse_resolution, default=None, help="WxH per view (default 512x512)"
    )
    parser.add_argument("--no-trace", action="store_true", help="skip the ray-set benchmarks")
    parser.add_argument(
        "--packet-sizes",
        action="store_true",
        help="also trace primary rays per tree and packet size over several views (the paper's Fig. 4)",
    )
    parser.add_argument(
        "--packet-coherence",
        action="store_true",
        help="also trace the BSP's 2x2 packets against packets of 4 copies of one ray (their coherence ceiling)",
    )
    parser.add_argument(
        "--packet-views",
        type=int,
        default=PACKET_VIEWS,
        help=f"views per scene of --packet-sizes (default {PACKET_VIEWS})",
    )
    parser.add_argument("--error-vs-time", action="store_true", help="also measure error against run time per strategy")
    parser.add_argument(
        "--cycles",
        action="store_true",
        help="with --error-vs-time: also Tandem and Cycles in headless Blender on a direct-light scene",
    )
    parser.add_argument("--error-scene", default=None, help="scene of --error-vs-time (default: cornell, else demo)")
    args = parser.parse_args(argv)
    args.error_resolution = (64, 64) if args.quick else (128, 128)
    args.error_samples = 16 if args.quick else 256
    args.reference_samples = 128 if args.quick else 2048
    args.walkthrough_resolution = args.walkthrough_resolution or ((128, 128) if args.quick else (512, 512))
    args.resolution = args.resolution or ((256, 256) if args.quick else (1024, 1024))
    args.repeat = args.repeat or (1 if args.quick else 3)
    args.tandem_trees = [t for t in args.trees if t in TANDEM_TREES]
    args.thread_counts = args.threads
    args.threads = args.threads[0]  # the walkthrough, error and packet-size parts use the first
    info = tandem_core.build_info()
    if args.isa in (None, ""):
        args.isas = [info["isa"]]
    elif args.isa == "all":
        args.isas = list(info["isa_supported"])
    else:
        args.isas = [i.strip() for i in args.isa.split(",") if i.strip()]
        unsupported = [i for i in args.isas if i not in info["isa_supported"]]
        if unsupported:
            parser.error(
                f"--isa: {', '.join(unsupported)} not supported here (have {', '.join(info['isa_supported'])})"
            )
    scenes = args.scenes or list(SCENES)

    records = [machine_record() | {"threads": args.thread_counts, "isas": args.isas}]
    for name in [] if args.no_trace else scenes:
        t0 = time.perf_counter()
        bench_scene(name, args, records)
        print(f"[bench] {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    if args.packet_sizes:
        for name in scenes:
            run_packet_sizes(name, args, records, EmbreeOracle)
    if args.packet_coherence:
        for name in scenes:
            run_packet_coherence(name, args, records, build_ray_sets)
    if args.walkthrough:
        for name in args.walkthrough_scenes or WALKTHROUGH_SCENES:
            run_walkthrough(name, args, records)
    if args.error_vs_time:
        name = args.error_scene or ("demo" if args.quick else "cornell")
        run_error_vs_time(name, args, records)
        if args.cycles:
            from tools.cycles_compare import run_cycles_error_vs_time

            run_cycles_error_vs_time(args, records)
    output = Path(args.json)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(records, indent=1) + "\n")
    summary = "\n".join(
        (
            markdown(records),
            packet_size_markdown(records),
            packet_coherence_markdown(records),
            walkthrough_markdown(records),
            error_markdown(records),
            cycles_markdown(records),
        )
    )
    machine = records[0]
    plots = (
        (packet_size_plot, "-packet-sizes.png"),
        (walkthrough_plot, "-walkthrough.png"),
        (error_vs_time_plot, "-error-vs-time.png"),
    )
    for plot, suffix in plots:
        written = plot(records, output.with_name(output.stem + suffix), machine)
        if written:
            print(f"wrote {written}")
    output.with_suffix(".md").write_text(summary)
    print(summary)
    print(f"wrote {output} and {output.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
