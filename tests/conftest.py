"""Shared fixtures: the repository on sys.path, the shared scenes (skipped when absent),
and an Embree oracle."""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tools.scenes import DEFAULT_SCENES_DIR, load_scene  # noqa: E402

SANITIZED = bool(os.environ.get("TANDEM_EXPECT_SANITIZED"))

# `build.py test --isa NAME` runs the suites with TANDEM_ISA=NAME: they must really trace
# with those kernels, not with a fallback chosen because the request was refused.
EXPECTED_ISA = os.environ.get("TANDEM_EXPECT_ISA")
if EXPECTED_ISA:
    import tandem_core

    if tandem_core.build_info()["isa"] != EXPECTED_ISA:
        raise RuntimeError(f"expected the {EXPECTED_ISA} kernels, got {tandem_core.build_info()}")

if SANITIZED:
    import tandem_core

    # `build.py test --sanitize` must test the sanitized build, not the one in .venv.
    if "sanitize" not in Path(tandem_core.__file__).parts:
        raise RuntimeError(f"expected the sanitized tandem_core, got {tandem_core.__file__}")


@pytest.fixture(scope="session")
def shared_scene():
    """Loads a shared research scene, or skips: a user's clone has no ../shared."""
    cache = {}

    def load(name):
        if name not in cache:
            try:
                cache[name] = load_scene(name)
            except FileNotFoundError:
                pytest.skip(f"../shared/scenes is not here ({DEFAULT_SCENES_DIR}); scene '{name}' unavailable")
        return cache[name]

    return load


@pytest.fixture
def restore_isa():
    """Puts back the trace kernels in use after a test that switches them."""
    import tandem_core

    before = tandem_core.build_info()["isa"]
    yield
    tandem_core.use_isa(before)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def pytest_configure(config):
    config.addinivalue_line("markers", "timing: asserts wall-clock bounds (skipped in sanitized builds)")


def pytest_collection_modifyitems(config, items):
    if not SANITIZED:
        return
    skip = pytest.mark.skip(reason="sanitized builds run 2-10x slower: wall-clock bounds do not apply")
    for item in items:
        if "timing" in item.keywords:
            item.add_marker(skip)
