#!/usr/bin/env python3
"""Tandem's one entry point: setup, build, render, test, bench.

Standard library only, so it runs with the machine's plain `python3`. Each command runs
the steps it needs first and skips the ones that are already up to date.
"""

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
REQUIREMENTS = ROOT / "requirements.txt"
NATIVE = ROOT / "native"
BUILD_DIR = ROOT / "build" / "native"
# Blender 4.2 to 5.0 embed Python 3.11; bpy 5.0.x wheels exist only for it.
PYTHON_VERSION = (3, 11)


def log(message):
    print(f"[build.py] {message}", flush=True)


def run(command, **kwargs):
    log(" ".join(str(c) for c in command))
    return subprocess.run([str(c) for c in command], check=False, **kwargs).returncode


def venv_python():
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def find_base_python():
    """A Python 3.11 to create the virtual environment with."""
    if sys.version_info[:2] == PYTHON_VERSION:
        return sys.executable
    wanted = "python{}.{}".format(*PYTHON_VERSION)
    found = shutil.which(wanted)
    if found:
        return found
    pyenv_root = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))
    for candidate in sorted(pyenv_root.glob("versions/{}.{}.*/bin/python".format(*PYTHON_VERSION)), reverse=True):
        return str(candidate)
    sys.exit(f"build.py: Python {wanted[6:]} is needed for bpy 5.0 (Blender's Python); install it and retry")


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
        f"-Cbuild-dir={BUILD_DIR / 'release'}",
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
    "test_robustness.py",
)


def build_sanitized():
    """The native module with AddressSanitizer and UBSan, in its own folder (never
    installed into .venv, so the normal build stays as it is)."""
    cmd_setup()
    folder = BUILD_DIR / "sanitize"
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


def cmd_test(args):
    rest = list(args.rest)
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
        ("robustness", "stiff and extreme cases over every tree and mode, as a table (see: -- --help)"),
        ("test", "run the test suite (extra arguments go to pytest; --sanitize: ASan + UBSan build)"),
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
        "robustness": cmd_robustness,
        "test": cmd_test,
    }
    result = handlers[args.command](args)
    sys.exit(result or 0)


if __name__ == "__main__":
    main()
