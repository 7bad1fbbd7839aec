"""The robustness suite (tools/robustness.py, `build.py robustness`) at test size: every
tree and mode passes every stiff and extreme case with no failure and within its stated
error threshold."""

import numpy as np
import pytest

from tools import robustness

# Rays per case: enough to hit each difficulty many times, small enough for CI.
TEST_SIZE = 1000


@pytest.mark.parametrize("case", list(robustness.CASES))
def test_case_has_no_failures(case):
    rng = np.random.default_rng([20261213, list(robustness.CASES).index(case)])
    rows = robustness.CASES[case](rng, TEST_SIZE)
    assert rows, "the case produced no measurements"
    failed = [r for r in rows if r["failures"]]
    assert not failed, robustness.markdown(failed)
    for r in rows:
        if r["threshold"] is not None and r["worst_error"] is not None:
            assert r["worst_error"] <= r["threshold"], r
    # Every tree and mode is covered (the build and shading cases have their own columns).
    if case not in ("stiff_builds", "shading"):
        assert {(r["tree"], r["mode"]) for r in rows} == set(robustness.TREES_MODES)
