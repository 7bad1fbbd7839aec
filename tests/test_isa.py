"""The trace kernels of every instruction set (SSE4.2, AVX2, AVX-512, as this CPU allows):
chosen at run time, overridable, reported, and giving bit-identical answers and images;
their objects share no inline code with the rest of the module."""

import os
import platform
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from meshes import room_with_objects, triangle_soup
from render_inputs import make_job, plane_scene, render_image

import tandem_core

ROOT = Path(__file__).resolve().parent.parent
SUPPORTED = tandem_core.build_info()["isa_supported"]
COMBOS = [(tree, mode) for tree in ("bvh", "bsp") for mode in ("single", "simd", "bundle")] + [("bvh", "wide")]


def answers(scene, origins, directions, tmax):
    out = {}
    for tree, mode in COMBOS:
        hits = scene.intersect(origins, directions, tmax=tmax, tree=tree, mode=mode)
        assert scene.last_stats()["isa"] == tandem_core.build_info()["isa"]
        out[(tree, mode)] = (
            hits["prim"],
            hits["t"],
            scene.occluded(origins, directions, tmax=tmax, tree=tree, mode=mode),
        )
    return out


def test_every_supported_isa_gives_the_same_answers(rng, restore_isa):
    vertices, indices = room_with_objects()
    soup_v, soup_i = triangle_soup(rng, count=1500)
    vertices = np.concatenate([vertices, soup_v]).astype(np.float32)
    indices = np.concatenate([indices, soup_i + len(vertices) - len(soup_v)]).astype(np.uint32)
    scene = tandem_core.Scene(vertices, indices)
    n = 8192
    origins = rng.uniform(-6, 6, (n, 3)).astype(np.float32)
    directions = rng.normal(size=(n, 3)).astype(np.float32)
    directions[::7, rng.integers(0, 3)] = 0.0  # axis-parallel lanes
    tmax = rng.uniform(0.5, 20.0, n).astype(np.float32)
    reference = None
    for isa in SUPPORTED:
        assert tandem_core.use_isa(isa) == isa
        got = answers(scene, origins, directions, tmax)
        if reference is None:
            reference = got
            continue
        for key, (prim, t, occluded) in got.items():
            np.testing.assert_array_equal(prim, reference[key][0], err_msg=f"{isa} {key}")
            np.testing.assert_array_equal(t, reference[key][1], err_msg=f"{isa} {key}")
            np.testing.assert_array_equal(occluded, reference[key][2], err_msg=f"{isa} {key}")


def test_renders_are_identical_with_every_isa(restore_isa):
    vertices, indices = plane_scene(with_blocker=True)
    images = {}
    for isa in SUPPORTED:
        tandem_core.use_isa(isa)
        job = make_job(vertices, indices, width=32, height=32, samples=4, ao_samples=2, ao_distance=1.0)
        images[isa], _ = render_image(job, 32, 32)
        assert job.stats()["isa"] == isa
    for isa, image in images.items():
        np.testing.assert_array_equal(image, images[SUPPORTED[0]], err_msg=isa)


def test_the_widest_supported_isa_is_the_default():
    env = {k: v for k, v in os.environ.items() if k not in ("TANDEM_ISA", "TANDEM_EXPECT_ISA")}
    out = subprocess.run(
        [sys.executable, "-c", "import tandem_core; print(tandem_core.build_info()['isa'])"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == SUPPORTED[-1]


@pytest.mark.parametrize("request_", ["sse42", "bogus"])
def test_tandem_isa_environment_variable(request_):
    env = dict(os.environ, TANDEM_ISA=request_)
    env.pop("TANDEM_EXPECT_ISA", None)
    out = subprocess.run(
        [sys.executable, "-c", "import tandem_core; i = tandem_core.build_info(); print(i['isa'], '|', i['isa_note'])"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    active, note = (part.strip() for part in out.stdout.split("|"))
    if request_ == "sse42":
        assert active == "sse42" and not note
    else:  # a bad value does not stop the module: the best kernels, and why
        assert active == SUPPORTED[-1] and "TANDEM_ISA ignored: unknown ISA 'bogus'" in note


def test_use_isa_rejects_what_this_build_or_cpu_cannot_run(restore_isa):
    with pytest.raises(ValueError, match="unknown ISA 'neon'"):
        tandem_core.use_isa("neon")
    assert tandem_core.use_isa("auto") == SUPPORTED[-1]


def _kernel_objects():
    build = ROOT / "build" / "native"
    return sorted(build.glob("*/CMakeFiles/tandem_kernels_*.dir/src/scene/trace_kernels.cpp.o"))


@pytest.mark.skipif(not shutil.which("objdump") or not shutil.which("nm"), reason="needs binutils (objdump, nm)")
def test_wide_kernel_objects_share_no_inline_code_compiled_for_their_isa():
    """A weak (inline) function the AVX2 or AVX-512 object defines outside its ISA
    namespace could be the copy the linker keeps for the whole module: it must not hold
    VEX/EVEX instructions, or a CPU without that ISA would crash in baseline code."""
    objects = [o for o in _kernel_objects() if "sse42" not in o.parts[-4] and "generic" not in o.parts[-4]]
    if not objects:
        pytest.skip("no kernel objects in build/native (module not built by build.py here)")
    for obj in objects:
        isa = obj.parts[-4].removeprefix("tandem_kernels_").removesuffix(".dir")
        weak = set()
        for line in subprocess.run(
            ["nm", "-C", "--defined-only", obj], capture_output=True, text=True
        ).stdout.splitlines():
            parts = line.split(" ", 2)
            if len(parts) == 3 and parts[1] in ("W", "V"):
                weak.add(parts[2])
        disassembly = subprocess.run(
            ["objdump", "-d", "-C", "--no-show-raw-insn", obj], capture_output=True, text=True
        ).stdout
        function, wide, offenders = None, 0, set()
        for line in disassembly.splitlines():
            header = re.match(r"^[0-9a-f]+ <(.*)>:$", line)
            if header:
                function = header.group(1)
                continue
            if function and re.search(r"\tv[a-z0-9]+\s", line):
                wide += 1
                if function in weak and f"tandem::{isa}::" not in function:
                    offenders.add(function)
        assert wide > 1000, f"{obj.name} ({isa}) has only {wide} VEX instructions: is its target pragma applied?"
        assert not offenders, f"{isa} object: shared inline code with {isa} instructions: {sorted(offenders)[:5]}"


def test_the_portable_scalar_fallback_compiles():
    """CPUs without SSE4.1 (arm64 among them) get the SIMD wrapper's scalar fallback: the
    kernels must compile with it, warning-free, even though this x86 build never uses it.
    Compiled for plain x86-64 (SSE2 only), where the wrapper takes the fallback."""
    compiler = shutil.which("g++") or shutil.which("clang++")
    if compiler is None:
        pytest.skip("no C++ compiler on PATH to compile the fallback with")
    source = ROOT / "native" / "src" / "scene" / "trace_kernels.cpp"
    command = [
        compiler,
        "-std=c++20",
        "-fsyntax-only",
        "-march=x86-64",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-DTANDEM_ISA=generic",
        "-DTANDEM_ISA_GENERIC=1",
        f"-I{ROOT / 'native' / 'src'}",
        str(source),
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-4000:]


# Lane-wise results of the SIMD wrapper's float operations on values where IEEE min/max
# conventions differ (NaN, signed zeros, infinities), printed as bit patterns.
SIMD_SEMANTICS_PROGRAM = r"""
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <limits>
#include "simd/vfloat4.h"
using tandem::vfloat4;
static std::uint32_t bits(float f) { std::uint32_t u; std::memcpy(&u, &f, 4); return u; }
int main() {
    std::printf("simd_sse %d\n", TANDEM_SIMD_SSE);  // which path this binary took
    std::int32_t shifted[4];
    tandem::store_truncated_shifted<3>(vfloat4(0.0f, 1.9f, 7.5f, 63.0f), shifted);
    std::printf("shifted %d %d %d %d\n", shifted[0], shifted[1], shifted[2], shifted[3]);
    const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
    const float values[] = {nan, -inf, -1.5f, -0.0f, 0.0f, 2.25f, inf};
    for (float x : values) {
        for (float y : values) {
            const vfloat4 a(x, y, 1.0f, -0.0f), b(y, x, -0.0f, 1.0f);
            const vfloat4 results[] = {tandem::vmin(a, b), tandem::vmax(a, b), tandem::max_or_low(a, b),
                                       tandem::select(a < b, a, b), tandem::select(a >= b, a, b)};
            for (const vfloat4& r : results) {
                for (int lane = 0; lane < 4; ++lane) std::printf("%08x ", bits(r[lane]));
            }
            std::printf("%08x %08x\n", bits(tandem::reduce_min(a)), bits(tandem::reduce_max(a)));
        }
    }
}
"""


def test_the_portable_scalar_fallback_computes_what_sse_computes(tmp_path):
    """min/max with NaNs and signed zeros: the fallback (non-x86 CPUs) must give the lanes
    SSE gives, since the traversals' robustness rests on them (vmin(t1, NaN) keeps t1)."""
    compiler = shutil.which("g++") or shutil.which("clang++")
    if compiler is None:
        pytest.skip("no C++ compiler on PATH to compile the wrapper with")
    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("the SSE path exists only on x86-64")
    source = tmp_path / "semantics.cpp"
    source.write_text(SIMD_SEMANTICS_PROGRAM)
    outputs = {}
    for name, march in (("sse", "x86-64-v2"), ("fallback", "x86-64")):
        binary = tmp_path / name
        command = [compiler, "-std=c++20", "-O1", f"-march={march}", "-ffp-contract=off", "-Wall", "-Werror"]
        command += [f"-I{ROOT / 'native' / 'src'}", str(source), "-o", str(binary)]
        build = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert build.returncode == 0, build.stderr[-4000:]
        outputs[name] = subprocess.run([str(binary)], capture_output=True, text=True, check=True).stdout
    sse, fallback = outputs["sse"].split("\n", 1), outputs["fallback"].split("\n", 1)
    assert (sse[0], fallback[0]) == ("simd_sse 1", "simd_sse 0"), "each binary must take its own path"
    assert sse[1].startswith("shifted 0 8 56 504\n")
    assert sse[1].count("\n") == 1 + 49
    assert fallback[1] == sse[1]
