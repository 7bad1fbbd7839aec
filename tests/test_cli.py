"""The README's commands: `build.py render` and `build.py bench`, end to end, and lint."""

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def build_py(*args, timeout=300):
    return subprocess.run(
        [sys.executable, str(ROOT / "build.py"), *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def read_png(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGBA"), dtype=np.float32) / 255.0


def test_render_demo_writes_a_png_with_content(tmp_path):
    out = tmp_path / "demo.png"
    result = build_py("render", "--resolution", "160x90", "--samples", "2", "-o", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Mrays/s" in result.stdout and "triangles" in result.stdout
    image = read_png(out)
    assert image.shape == (90, 160, 4)
    assert image[..., 3].min() == 1.0
    rgb = image[..., :3]
    assert rgb.std() > 0.05, "the image should not be flat"
    # Suzanne (orange) sits left of centre (PNG rows top-down).
    assert rgb[45, 50, 0] > rgb[45, 50, 2]
    assert "secondary:" in result.stdout and "left out: AO rays" in result.stdout


def test_render_strategy_and_stats_json(tmp_path):
    out, stats_path = tmp_path / "demo.exr", tmp_path / "stats.json"
    result = build_py(
        "render",
        "--resolution",
        "64x36",
        "--samples",
        "1",
        "--strategy",
        "bsp",
        "--ao-samples",
        "2",
        "--gi-bounces",
        "1",
        "--max-depth",
        "2",
        "--seed",
        "3",
        "--threads",
        "1",
        "--stats-json",
        str(stats_path),
        "-o",
        str(out),
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert out.exists()
    stats = json.loads(stats_path.read_text())
    assert stats["strategy"] == "bsp" and stats["threads"] == 1
    assert stats["trees"]["bsp"]["built"] and not stats["trees"]["bvh"]["built"]
    assert set(stats["ray_types"]) == {"primary", "shadow", "secondary", "ao", "gi"}
    for entry in stats["ray_types"].values():
        assert entry["rays"] > 0 and entry["seconds"] > 0 and entry["tree"] == "bsp"
    assert isinstance(stats["left_out"], list)


def test_render_rejects_an_unknown_output_type(tmp_path):
    result = build_py("render", "--resolution", "16x16", "-o", str(tmp_path / "x.jpg"))
    assert result.returncode != 0 and ".png or .exr" in result.stderr


def test_render_of_a_blend_file_leaves_it_untouched(tmp_path):
    blend = tmp_path / "scene.blend"
    make = (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "import bpy, addon; addon.register();"
        "from tools.blender_scenes import build_demo_scene;"
        "s = build_demo_scene(); s.render.engine = 'TANDEM'; s.tandem.samples = 1;"
        "s.render.resolution_x, s.render.resolution_y = 64, 36;"
        "bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])"
    )
    subprocess.run([sys.executable, "-c", make, str(ROOT), str(blend)], check=True, capture_output=True, timeout=120)
    before = hashlib.sha256(blend.read_bytes()).hexdigest()
    mtime = blend.stat().st_mtime_ns
    out = tmp_path / "blend.exr"
    result = build_py("render", str(blend), "-o", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    assert out.stat().st_size > 0 and "64x36" in result.stdout
    assert hashlib.sha256(blend.read_bytes()).hexdigest() == before and blend.stat().st_mtime_ns == mtime


def test_render_passes_into_a_multilayer_exr(tmp_path):
    from tools.exr import read_exr, read_pass

    out, stats_path = tmp_path / "demo.exr", tmp_path / "stats.json"
    result = build_py(
        "render", "--resolution", "64x36", "--samples", "1", "--passes", "depth,normal,ao",
        "-o", str(out), "--stats-json", str(stats_path),
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "passes: combined, depth, normal, ao" in result.stdout
    channels = read_exr(out)
    depth = read_pass(channels, "ViewLayer", "Depth", "Z")
    normal = read_pass(channels, "ViewLayer", "Normal", "XYZ")
    ao = read_pass(channels, "ViewLayer", "Ambient Occlusion", "RGB")
    assert depth.shape == (36, 64, 1) and normal.shape == ao.shape == (36, 64, 3)
    # The demo room: surfaces a few metres away with unit normals, a little sky far away.
    surface = depth[..., 0] < 1e9
    assert surface.mean() > 0.8 and np.all(depth[~surface] == 1e10)
    assert depth[surface].min() > 1.0 and depth[surface].max() < 20.0
    length = np.linalg.norm(normal, axis=-1)
    assert np.median(length[surface]) == pytest.approx(1.0, abs=1e-5) and np.all(length[~surface] == 0.0)
    assert ao.min() >= 0.0 and ao.max() <= 1.0 and ao.mean() < 0.99
    stats = json.loads(stats_path.read_text())
    assert stats["passes_computed"] == ["combined", "depth", "normal", "ao"]
    assert not any("pass: off" in reason for reason in stats["left_out"])
    result = build_py("render", "--resolution", "16x16", "--passes", "depth,albedo", "-o", str(out))
    assert result.returncode != 0 and "depth, normal, ao" in result.stderr


ANIMATED_BLEND = (
    "import sys; sys.path.insert(0, sys.argv[1]);"
    "import bpy, addon; addon.register();"
    "from blender_helpers import plane_under_light;"
    "s = plane_under_light(); s.tandem.samples = 1;"
    "bpy.ops.mesh.primitive_cube_add(size=0.8, location=(-1.5, 0.0, 0.4)); c = bpy.context.active_object;"
    "c.keyframe_insert('location', frame=1); c.location.x = 1.5; c.keyframe_insert('location', frame=7);"
    "s.frame_start, s.frame_end = 1, 7;"
    "bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])"
)


def test_render_frames_of_an_animated_blend_to_numbered_files(tmp_path):
    blend = tmp_path / "anim.blend"
    subprocess.run(
        [sys.executable, "-c", ANIMATED_BLEND, str(ROOT / "tests"), str(blend)],
        check=True,
        capture_output=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    before = hashlib.sha256(blend.read_bytes()).hexdigest()
    result = build_py("render", str(blend), "--frames", "1-3", "-o", str(tmp_path / "out_####.png"))
    assert result.returncode == 0, result.stdout + result.stderr
    images = [read_png(tmp_path / f"out_{f:04d}.png") for f in (1, 2, 3)]
    assert all(image.shape == (32, 32, 4) for image in images)
    # The cube moves by 0.5 per frame: every frame differs from the one before.
    assert not np.array_equal(images[0], images[1]) and not np.array_equal(images[1], images[2])
    assert "frame 3:" in result.stdout
    result = build_py("render", str(blend), "--frames", "1,4,7", "-o", str(tmp_path / "f_##.exr"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert sorted(p.name for p in tmp_path.glob("f_*")) == ["f_01.exr", "f_04.exr", "f_07.exr"]
    assert hashlib.sha256(blend.read_bytes()).hexdigest() == before
    result = build_py("render", str(blend), "--frames", "3-1")
    assert result.returncode != 0 and "frames must look like" in result.stderr


def test_bench_quick_writes_records_that_agree_with_embree(tmp_path):
    out = tmp_path / "bench.json"
    result = build_py(
        "bench",
        "--quick",
        "--scene",
        "demo",
        "--json",
        str(out),
        "--walkthrough",
        "--walkthrough-scene",
        "demo",
        "--views",
        "2",
        "--error-vs-time",
        "--cycles",
        "--packet-sizes",
        "--packet-views",
        "2",
        "--packet-coherence",
    )
    assert result.returncode == 0, result.stdout + result.stderr
    records = json.loads(out.read_text())
    traces = [r for r in records if r["kind"] == "trace"]
    builds = [r for r in records if r["kind"] == "build"]
    assert {(r["tree"], r["mode"], r["ray_type"]) for r in traces} == {
        (tree, mode, ray)
        for tree, modes in (
            ("bvh", ("single", "simd", "bundle", "wide")),
            ("bsp", ("single", "simd", "bundle")),
            ("embree", ("single",)),
            ("embree-fast", ("single",)),
        )
        for mode in modes
        for ray in ("primary", "shadow", "secondary", "ao")
    }
    for r in traces:
        assert r["rays"] > 0 and r["seconds"] > 0 and r["mrays_per_s"] > 0
        assert r["agree_vs_embree"] >= 0.9999
    bvh = next(r for r in builds if r["tree"] == "bvh")
    assert bvh["nodes"] > 0 and bvh["tri_refs"] == bvh["triangles"] and bvh["bytes"] > 0
    bsp = next(r for r in builds if r["tree"] == "bsp")
    assert bsp["nodes"] > 0 and bsp["tri_refs"] >= bsp["triangles"] and bsp["mean_tris_per_leaf"] > 0
    summary = (tmp_path / "bench.md").read_text()
    assert summary.count("| demo |") >= 28
    walk = [r for r in records if r["kind"] == "walkthrough"]
    assert {r["strategy"] for r in walk} == {"bsp", "bvh", "coupled"}
    for strategy in ("bsp", "bvh", "coupled"):
        types = {r["ray_type"]: r for r in walk if r["strategy"] == strategy}
        assert {"all", "primary", "shadow", "secondary", "ao"} <= set(types)
        assert all(r["views"] == 2 and r["rays"] > 0 and r["mrays_per_s"] > 0 for r in types.values())
    # The same rays whatever the strategy: only their speed differs.
    rays = {(r["ray_type"], r["strategy"]): r["rays"] for r in walk}
    assert all(rays[(t, "bsp")] == rays[(t, "coupled")] == rays[(t, "bvh")] for t, _ in rays)
    assert "coupled vs bsp" in summary
    errors = [r for r in records if r["kind"] == "error_vs_time"]
    assert {r["strategy"] for r in errors} == {"bsp", "bvh", "coupled", "tandem", "cycles"}
    for engine in ("tandem", "cycles"):
        mine = [r for r in errors if r["strategy"] == engine]
        assert [r["samples"] for r in mine] == [1, 2, 4, 8, 16] and {r["scene"] for r in mine} == {"direct-light"}
        assert mine[-1]["relative_rmse"] < 0.5 * mine[0]["relative_rmse"]
    assert "Cycles / Tandem time" in summary
    sizes = [r for r in records if r["kind"] == "packet_size"]
    import tandem_core

    wide = f"wide {tandem_core.build_info()['wide_packet_width']}"
    assert {(r["tree"], r["packet"]) for r in sizes} == {("embree", "single"), ("bvh", wide)} | {
        (tree, packet) for tree in ("bsp", "bvh") for packet in ("single", "2x2", "4x4", "8x8", "16x16")
    }
    assert {r["view"] for r in sizes} == {0, 1} and all(r["mrays_per_s"] > 0 for r in sizes)
    assert (tmp_path / "bench-packet-sizes.png").stat().st_size > 0
    coherence = [r for r in records if r["kind"] == "packet_coherence"]
    assert {(r["scene"], r["ray_type"]) for r in coherence} == {
        ("demo", ray_type)
        for ray_type in (
            "primary",
            "ao",
            "ao-one-sample",
            "ao-one-origin",
            "ao-shuffled",
            "ao-random-rays",
            "ao-per-point",
        )
    }
    for r in coherence:
        # A packet of 4 copies of a ray answers, lane by lane, as that ray alone.
        assert r["copies_agree"] and r["copies_follow_lead"] and r["lead_rays"] == r["rays"] // 4
        assert r["speedup"] > 0 and r["ceiling"] > 0 and r["copy_cost"] > 0
        # A packet step counts once for its lanes and visits the nodes some lane's interval
        # overlaps, so per ray it takes no more than the rays alone (the packet-wide clip to
        # the root box, one per packet, costs a quarter of the rays' four).
        assert r["packet_box_tests_per_ray"] <= r["box_tests_per_ray"] + 1e-9
    assert "coherence ceiling" in summary
    for strategy in ("bsp", "bvh", "coupled"):
        mine = [r for r in errors if r["strategy"] == strategy]
        # Snapshots are taken by polling, so on a loaded machine a short pass can be missed.
        samples = [r["samples"] for r in mine]
        assert samples == sorted(set(samples)) and set(samples) <= {2, 4, 8, 16} and samples[-1] == 16
        assert len(samples) >= 3 and {r["scene"] for r in mine} == {"demo"}
        assert mine[-1]["relative_rmse"] < mine[0]["relative_rmse"] and all(r["seconds"] > 0 for r in mine)
    assert (tmp_path / "bench-error-vs-time.png").stat().st_size > 0
    assert (tmp_path / "bench-walkthrough.png").stat().st_size > 0


def test_bench_coupled_routes_per_isa_and_thread_count(tmp_path):
    """--trees coupled traces each ray type on the coupled dispatcher's route (the same one
    the renderer reports), once per ISA and thread count, with Embree on the same rays."""
    import tandem_core

    out = tmp_path / "bench.json"
    result = build_py(
        "bench", "--quick", "--scene", "demo", "--json", str(out), "--trees", "coupled,embree",
        "--threads", "1,2", "--isa", "all",
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    records = json.loads(out.read_text())
    coupled = [r for r in records if r["kind"] == "trace" and r["tree"] == "coupled"]
    isas = tandem_core.build_info()["isa_supported"]
    assert {(r["ray_type"], r["isa"], r["threads"]) for r in coupled} == {
        (ray, isa, n) for ray in ("primary", "shadow", "secondary", "ao") for isa in isas for n in (1, 2)
    }
    coherent = {"primary": True, "shadow": True, "secondary": False, "ao": False}
    for isa in isas:
        tandem_core.use_isa(isa)
        try:
            expected = {ray: " ".join(tandem_core.route("coupled", ray, c)) for ray, c in coherent.items()}
        finally:
            tandem_core.use_isa("auto")
        assert {r["ray_type"]: r["route"] for r in coupled if r["isa"] == isa} == expected, isa
        if isa == "sse42":  # 4-wide SIMD: the paper's Fig. 5
            assert expected == {
                "primary": "bvh bundle",
                "shadow": "bvh bundle",
                "secondary": "bsp simd",
                "ao": "bsp simd",
            }
    assert all(r["agree_vs_embree"] >= 0.9999 for r in coupled)
    summary = (tmp_path / "bench.md").read_text()
    assert "| route | isa | threads |" in summary and "vs 1 thread" in summary
    # Speedups compare wall time with wall time, beside the speedup of work sharing no memory.
    for r in coupled:
        assert r["wall_seconds"] > 0
        if r["threads"] == 2:
            # Recorded, not bounded: 2 is the ideal, but a shared 2-vCPU machine that slows one
            # of the short timing rounds has given 2.53 and, with another job running, 6.1.
            assert math.isfinite(r["probe_speedup"]) and r["probe_speedup"] > 0.0
    assert "| independent work |" in summary
    if len(isas) > 1:
        assert f"{isas[1]} vs {isas[0]}" in summary


@pytest.mark.parametrize("paths", [["addon", "tools", "tests", "build.py"]])
def test_python_is_ruff_clean(paths):
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", *paths], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stdout + result.stderr
