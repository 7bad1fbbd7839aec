#!/usr/bin/env python3
"""Tandem's one entry point: setup, build, render, test, bench.

Standard library only, so it runs with the machine's plain `python3`. Each command runs
the steps it needs first and skips the ones that are already up to date.
"""

import argparse
import hashlib
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
NATIVE = ROOT / "native"
BUILD_DIR = ROOT / "build" / "native"
# The Pythons Tandem runs and is tested under, each with its own virtual environment,
# pinned requirements and native build folder: Blender 4.2 to 5.0 embed Python 3.11
# (bpy 5.0.x wheels exist only for it), Blender 5.1+ embeds 3.13 (bpy 5.1.x).
PYTHONS = {
    (3, 11): (".venv", "requirements.txt", "release"),
    (3, 13): (".venv-py313", "requirements-py313.txt", "release-py313"),
}
DEFAULT_PYTHON = (3, 11)
# `build.py test --python 3.13` sets this, so the build.py commands its tests run use the
# same environment.
PYTHON_ENV_VAR = "TANDEM_PYTHON"


def parse_python_version(text):
    try:
        version = tuple(int(part) for part in text.split("."))
    except ValueError:
        version = ()
    if version not in PYTHONS:
        known = ", ".join("{}.{}".format(*v) for v in PYTHONS)
        sys.exit(f"build.py: --python must be one of {known}, got '{text}'")
    return version


def select_python(version):
    """Makes `version`'s environment the one every command uses (and hands it on to the
    build.py commands that tests start)."""
    global PYTHON_VERSION, VENV, REQUIREMENTS, NATIVE_BUILD_DIR
    folder, requirements, build = PYTHONS[version]
    PYTHON_VERSION = version
    VENV = ROOT / folder
    REQUIREMENTS = ROOT / requirements
    NATIVE_BUILD_DIR = BUILD_DIR / build
    if version == DEFAULT_PYTHON:
        os.environ.pop(PYTHON_ENV_VAR, None)
    else:
        os.environ[PYTHON_ENV_VAR] = "{}.{}".format(*version)


select_python(parse_python_version(os.environ[PYTHON_ENV_VAR]) if os.environ.get(PYTHON_ENV_VAR) else DEFAULT_PYTHON)


def log(message):
    print(f"[build.py] {message}", flush=True)


def run(command, **kwargs):
    log(" ".join(str(c) for c in command))
    return subprocess.run([str(c) for c in command], check=False, **kwargs).returncode


def venv_python():
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def find_base_python():
    """A Python of the selected version to create the virtual environment with."""
    if sys.version_info[:2] == PYTHON_VERSION:
        return sys.executable
    found = find_python(PYTHON_VERSION)
    if found is None:
        bpy_line = next(
            (line.strip() for line in REQUIREMENTS.read_text().splitlines() if line.startswith("bpy")), "bpy"
        )
        sys.exit(
            "build.py: Python {}.{} is needed for {} (Blender's Python); install it (e.g. with pyenv) and retry".format(
                *PYTHON_VERSION, bpy_line
            )
        )
    return found


def digest(paths):
    h = hashlib.sha256()
    for path in paths:
        h.update(str(path.relative_to(ROOT)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def native_sources():
    files = [NATIVE / "CMakeLists.txt", NATIVE / "pyproject.toml"]
    files += sorted(p for p in (NATIVE / "src").rglob("*") if p.is_file())
    return files


def stamp_matches(name, value):
    stamp = VENV / f".tandem-{name}"
    return stamp.exists() and stamp.read_text() == value


def write_stamp(name, value):
    (VENV / f".tandem-{name}").write_text(value)


def cmd_setup(_args=None):
    if not venv_python().exists():
        base = find_base_python()
        log(f"creating {VENV} with {base}")
        if run([base, "-m", "venv", VENV]) != 0:
            sys.exit("build.py: could not create the virtual environment")
    wanted = digest([REQUIREMENTS])
    if stamp_matches("requirements", wanted):
        return
    log("installing pinned requirements (bpy is large: this takes a few minutes the first time)")
    if run([venv_python(), "-m", "pip", "install", "--upgrade", "pip"]) != 0:
        sys.exit("build.py: pip upgrade failed")
    if run([venv_python(), "-m", "pip", "install", "-r", REQUIREMENTS]) != 0:
        sys.exit("build.py: installing requirements failed")
    write_stamp("requirements", wanted)


def cmd_build(_args=None):
    cmd_setup()
    wanted = digest(native_sources())
    if stamp_matches("native", wanted):
        return
    command = [
        venv_python(),
        "-m",
        "pip",
        "install",
        "--no-build-isolation",
        "--no-deps",
        "--quiet",
        NATIVE,
        f"-Cbuild-dir={NATIVE_BUILD_DIR}",
    ]
    if run(command) != 0:
        sys.exit("build.py: building the native module failed")
    write_stamp("native", wanted)


def tool(script, extra):
    cmd_build()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return run([venv_python(), ROOT / "tools" / script, *extra], env=env, cwd=ROOT)


def cmd_render(args):
    return tool("render.py", args.rest)


def cmd_bench(args):
    return tool("bench.py", args.rest)


# The package's wheels: 3.11 (Blender 4.2-5.0) always; 3.13 (Blender 5.1+) where a Python
# 3.13 is installed.
PACKAGE_PYTHONS = ((3, 11), (3, 13))
# What building a wheel needs, pinned as in requirements.txt.
WHEEL_BUILD_REQUIREMENTS = ("nanobind==3.1.0", "scikit-build-core==1.2.0")


def find_python(version):
    """A working Python of `version` (on PATH or under pyenv), or None. Each candidate is
    run once: a pyenv shim on PATH may exist without its version being active."""
    wanted = "python{}.{}".format(*version)
    pyenv_root = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))
    candidates = [shutil.which(wanted)]
    candidates += [
        str(c) for c in sorted(pyenv_root.glob("versions/{}.{}.*/bin/python".format(*version)), reverse=True)
    ]
    check = "import sys; print('%d.%d' % sys.version_info[:2])"
    for candidate in filter(None, candidates):
        out = subprocess.run([candidate, "-c", check], capture_output=True, text=True, check=False)
        if out.returncode == 0 and out.stdout.strip() == "{}.{}".format(*version):
            return candidate
    return None


def wheel_builder(version):
    """A virtual environment of Python `version` that can build the native wheel: the
    version's own environment (made small here if it does not exist yet; `build.py test
    --python` fills it up later)."""
    if version == PYTHON_VERSION:
        return venv_python()
    folder = ROOT / PYTHONS[version][0]
    python = folder / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    base = python if python.exists() else find_python(version)
    if base is None:
        return None
    if not python.exists() and run([base, "-m", "venv", folder]) != 0:
        sys.exit(f"build.py: could not create {folder}")
    wanted = ",".join(WHEEL_BUILD_REQUIREMENTS)
    stamp = folder / ".tandem-wheel-requirements"
    if not (stamp.exists() and stamp.read_text() == wanted):
        if run([python, "-m", "pip", "install", "--quiet", *WHEEL_BUILD_REQUIREMENTS]) != 0:
            sys.exit(f"build.py: installing the wheel build requirements into {folder} failed")
        stamp.write_text(wanted)
    return python


def build_wheel(python, build_dir, out_dir):
    before = set(out_dir.glob("*.whl"))
    command = [
        python,
        "-m",
        "pip",
        "wheel",
        "--no-build-isolation",
        "--no-deps",
        "--quiet",
        NATIVE,
        "-w",
        out_dir,
        f"-Cbuild-dir={build_dir}",
    ]
    if run(command) != 0:
        sys.exit("build.py: building the tandem_core wheel failed")
    made = sorted(set(out_dir.glob("*.whl")) - before) or sorted(out_dir.glob("*.whl"))
    return made[-1]


def blender_platform():
    machine = platform.machine().lower()
    arch = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}.get(machine, machine)
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}.get(sys.platform, sys.platform)
    return f"{system}-{arch}"


def blender_extension_tool():
    """Blender's own extension builder and validator, shipped inside bpy."""
    found = sorted((VENV / "lib").glob("python3*/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        sys.exit("build.py: bpy's extension tool (bl_pkg/cli/blender_ext.py) was not found in .venv")
    return found[-1]


def manifest_with_wheels(wheels, platform_name):
    text = (ROOT / "blender_manifest.toml").read_text()
    lines = [line for line in text.splitlines() if not line.startswith(("platforms", "wheels"))]
    lines.append(f'platforms = ["{platform_name}"]')
    lines.append("wheels = [" + ", ".join(f'"./wheels/{w.name}"' for w in wheels) + "]")
    return "\n".join(lines) + "\n"


def cmd_package(_args=None):
    """dist/tandem-<version>-<platform>.zip: the add-on with tandem_core wheels for Python
    3.11 (Blender 4.2-5.0) and, where a Python 3.13 exists here, 3.13 (Blender 5.1+)."""
    cmd_build()
    dist = ROOT / "dist"
    wheel_dir = dist / "wheels"
    if wheel_dir.exists():
        shutil.rmtree(wheel_dir)
    wheel_dir.mkdir(parents=True)
    # Each version's release build folder is reused: its wheel costs no recompilation.
    wheels = []
    for version in PACKAGE_PYTHONS:
        python = wheel_builder(version)
        if python is None:
            if version == DEFAULT_PYTHON:
                sys.exit("build.py: the package needs Python {}.{} for its main wheel".format(*version))
            log("no Python {}.{} here: the package has no wheel for it".format(*version))
            continue
        wheels.append(build_wheel(python, BUILD_DIR / PYTHONS[version][2], wheel_dir))
    stage = dist / "stage" / "tandem"
    if stage.exists():
        shutil.rmtree(stage)
    shutil.copytree(ROOT / "addon", stage, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    (stage / "wheels").mkdir()
    for wheel in wheels:
        shutil.copy2(wheel, stage / "wheels" / wheel.name)
    platform_name = blender_platform()
    (stage / "blender_manifest.toml").write_text(manifest_with_wheels(wheels, platform_name))
    version = next(
        line.split("=", 1)[1].strip().strip('"')
        for line in (ROOT / "blender_manifest.toml").read_text().splitlines()
        if line.startswith("version")
    )
    archive = dist / f"tandem-{version}-{platform_name}.zip"
    if archive.exists():
        archive.unlink()
    tool = blender_extension_tool()
    command = [venv_python(), tool, "build", "--source-dir", stage, "--output-filepath", archive]
    if run(command) != 0 or run([venv_python(), tool, "validate", archive]) != 0:
        sys.exit("build.py: Blender's extension tool rejected the package")
    log(f"wrote {archive} ({', '.join(w.name for w in wheels)})")
    return 0


def cmd_robustness(args):
    return tool("robustness.py", args.rest)


# Tests that exercise the native code directly; the Blender ones load bpy, whose own
# native code is not built for the sanitizers.
SANITIZED_TESTS = (
    "test_trace_oracle.py",
    "test_bad_input.py",
    "test_bvh.py",
    "test_packet_modes.py",
    "test_bsp.py",
    "test_render_job.py",
    "test_coupled.py",
    "test_render_passes.py",
    "test_materials.py",
    "test_emitters.py",
    "test_textures.py",
    "test_factor_textures.py",
    "test_texture_ops.py",
    "test_normal_maps.py",
    "test_bump.py",
    "test_procedural.py",
    "test_robustness.py",
)


def build_sanitized():
    """The native module with AddressSanitizer and UBSan, in its own folder (never
    installed into .venv, so the normal build stays as it is)."""
    cmd_setup()
    folder = NATIVE_BUILD_DIR.with_name(NATIVE_BUILD_DIR.name.replace("release", "sanitize"))
    configure = [
        "cmake",
        "-S",
        NATIVE,
        "-B",
        folder,
        "-DCMAKE_BUILD_TYPE=RelWithDebInfo",
        "-DTANDEM_SANITIZE=ON",
        f"-DPython_EXECUTABLE={venv_python()}",
    ]
    if run(configure) != 0 or run(["cmake", "--build", folder, "-j", str(os.cpu_count() or 2)]) != 0:
        sys.exit("build.py: building the sanitized native module failed")
    return folder


def sanitizer_runtime():
    """The ASan runtime and libstdc++, preloaded: the Python interpreter is neither
    instrumented nor linked with libstdc++, and ASan must find the C++ exception entry
    points when it starts."""
    for compiler in ("gcc", "cc", "clang"):
        if not shutil.which(compiler):
            continue
        paths = []
        for library in ("libasan.so", "libstdc++.so"):
            out = subprocess.run([compiler, f"-print-file-name={library}"], capture_output=True, text=True)
            path = out.stdout.strip()
            if out.returncode == 0 and os.path.isabs(path) and Path(path).exists():
                paths.append(path)
        if len(paths) == 2:
            return " ".join(paths)
    sys.exit("build.py: libasan.so not found (install gcc's AddressSanitizer runtime)")


def take_option(rest, name):
    """Removes `--name VALUE` or `--name=VALUE` from `rest`; returns VALUE or None."""
    for k, arg in enumerate(rest):
        if arg == name and k + 1 < len(rest):
            value = rest[k + 1]
            del rest[k : k + 2]
            return value
        if arg.startswith(name + "="):
            del rest[k]
            return arg.split("=", 1)[1]
    return None


# The correctness and robustness suites `test --isa` runs once per instruction set.
ISA_TESTS = (*SANITIZED_TESTS, "test_isa.py")


def supported_isas():
    """The trace kernels this build has and this CPU runs, baseline first."""
    out = subprocess.run(
        [venv_python(), "-c", "import tandem_core; print(' '.join(tandem_core.build_info()['isa_supported']))"],
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.split()


def test_isas(requested, rest):
    """Runs ISA_TESTS with each ISA's kernels (TANDEM_ISA); `requested`: a name, a comma
    list, or "all" for every ISA this CPU supports."""
    cmd_build()
    supported = supported_isas()
    isas = supported if requested == "all" else requested.split(",")
    missing = [isa for isa in isas if isa not in supported]
    if missing:
        sys.exit(f"build.py: this build/CPU cannot run {', '.join(missing)} (supported: {', '.join(supported)})")
    tests = [ROOT / "tests" / name for name in ISA_TESTS]
    failed = []
    for isa in isas:
        log(f"tests with the {isa} kernels")
        env = dict(os.environ, PYTHONUNBUFFERED="1", TANDEM_ISA=isa, TANDEM_EXPECT_ISA=isa)
        if run([venv_python(), "-m", "pytest", *tests, *rest], env=env, cwd=ROOT) != 0:
            failed.append(isa)
    if failed:
        log(f"failed with: {', '.join(failed)}")
        return 1
    log(f"passed with every ISA: {', '.join(isas)}")
    return 0


def cmd_test(args):
    rest = list(args.rest)
    python = take_option(rest, "--python")
    if python is not None:
        select_python(parse_python_version(python))
        log("testing under Python {}.{} ({})".format(*PYTHON_VERSION, VENV.name))
    requested_isa = take_option(rest, "--isa")
    if requested_isa is not None:
        return test_isas(requested_isa, rest)
    if "--sanitize" in rest:
        rest.remove("--sanitize")
        folder = build_sanitized()
        env = dict(
            os.environ,
            PYTHONUNBUFFERED="1",
            PYTHONPATH=os.pathsep.join([str(folder), str(ROOT)]),
            LD_PRELOAD=sanitizer_runtime(),
            # Python's allocator is not leak-clean by design; UB stops the test at once.
            ASAN_OPTIONS="detect_leaks=0:abort_on_error=1",
            UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1",
            TANDEM_EXPECT_SANITIZED="1",
        )
        tests = [ROOT / "tests" / name for name in SANITIZED_TESTS]
        return run([venv_python(), "-m", "pytest", *tests, *rest], env=env, cwd=ROOT)
    cmd_build()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return run([venv_python(), "-m", "pytest", ROOT / "tests", *rest], env=env, cwd=ROOT)


def main():
    parser = argparse.ArgumentParser(
        prog="build.py", description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("setup", help="create .venv and install the pinned requirements")
    sub.add_parser("build", help="compile the native module tandem_core into .venv")
    for name, help_text in (
        ("render", "render a scene with the Tandem engine (see: build.py render -- --help)"),
        ("bench", "trace benchmark ray sets through Tandem and Embree (see: build.py bench -- --help)"),
        ("package", "write the Blender extension zip with its native wheels into dist/"),
        ("robustness", "stiff and extreme cases over every tree and mode, as a table (see: -- --help)"),
        (
            "test",
            "run the test suite (extra arguments go to pytest; --sanitize: ASan + UBSan build; "
            "--isa all|sse42,avx2,...: the correctness suites once per ISA)",
        ),
    ):
        p = sub.add_parser(name, help=help_text, add_help=name == "test" and False)
        p.add_argument("rest", nargs=argparse.REMAINDER)
    args, unknown = parser.parse_known_args()
    if hasattr(args, "rest"):
        args.rest = [a for a in (unknown + args.rest) if a != "--"]
    elif unknown:
        parser.error(f"unrecognised arguments: {' '.join(unknown)}")
    handlers = {
        "setup": cmd_setup,
        "build": cmd_build,
        "render": cmd_render,
        "bench": cmd_bench,
        "package": cmd_package,
        "robustness": cmd_robustness,
        "test": cmd_test,
    }
    result = handlers[args.command](args)
    sys.exit(result or 0)


if __name__ == "__main__":
    main()
