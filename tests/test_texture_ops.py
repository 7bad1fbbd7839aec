"""Texture ops (native renderer): the steps the colour and math nodes after an image apply
to each lookup (affine maps with clamps, colour-to-float conversion, Color Ramp tables),
the bounds the render plan reads through them, and validation of bad ops."""

import numpy as np
import pytest
from render_inputs import make_job, render_image
from test_factor_textures import LUMINANCE, f32, texel_centre_uvs
from test_textures import quad, render

# Entries of a Color Ramp table as Cycles makes it (RAMP_TABLE_SIZE + 1, colour_nodes.py).
RAMP_ENTRIES = 257


def affine(matrix, offset, low=None, high=None):
    step = {"kind": "affine", "matrix": np.asarray(matrix, np.float64), "offset": np.asarray(offset, np.float64)}
    if low is not None:
        step["low"] = low
    if high is not None:
        step["high"] = high
    return step


def apply_reference(ops, colour):
    """The ops in float32, step by step as texture_ops.h applies them."""
    c = np.array(colour, np.float32)
    for op in ops:
        if op["kind"] == "grey":
            g = c[0] if c[0] == c[1] == c[2] else np.float32(c @ LUMINANCE)
            c = np.full(3, g, np.float32)
        elif op["kind"] == "ramp":
            table = np.asarray(op["table"], np.float32)
            last = np.float32(len(table) - 1)
            f = np.float32(min(max(c[0], 0.0), 1.0)) * last
            i = int(min(f, last))
            t = np.float32(f - np.float32(i))
            c = table[i] if not (op.get("interpolate", True) and t > 0) else table[i] * (1 - t) + table[i + 1] * t
        else:
            m, b = np.asarray(op["matrix"], np.float32), np.asarray(op["offset"], np.float32)
            c = np.clip(m @ c + b, op.get("low", -np.inf), op.get("high", np.inf)).astype(np.float32)
    return c


def base_colour_of(texel, ops):
    """The base colour a 1 x 1 texture of `texel` gives through `ops`: the render over the
    untextured one, every point at the texel centre."""
    vertices, indices, _ = quad()
    white = render(vertices, indices, samples=4)
    textured = render(
        vertices,
        indices,
        samples=4,
        textures=[{"pixels": np.full((1, 1, 3), texel, np.float32), "ops": ops}],
        base_color_texture=np.array([0], np.int32),
        corner_uvs=texel_centre_uvs(len(indices)),
    )
    return (textured / white).reshape(-1, 3).mean(axis=0)


RAMP = np.stack(
    [np.linspace(0.2, 0.9, RAMP_ENTRIES), np.linspace(1.0, 0.0, RAMP_ENTRIES) ** 2, np.full(RAMP_ENTRIES, 0.5)], axis=1
)

CASES = {
    # Mix Multiply at 0.7 with orange, on a colour: diagonal.
    "diagonal": ([affine(np.diag([0.3 + 0.7 * 1.0, 0.3 + 0.7 * 0.6, 0.3 + 0.7 * 0.3]), [0, 0, 0])], (0.8, 0.4, 0.6)),
    # Invert then Brightness/Contrast (clamped at 0 below).
    "invert, contrast": (
        [affine(np.eye(3) * (1 - 1.6), [0.8] * 3), affine(np.eye(3) * 1.3, [0.05 - 0.15] * 3, low=0.0)],
        (0.8, 0.4, 0.02),
    ),
    # Luminance as a Mix factor between two colours, clamped to [0, 1] first.
    "mask": (
        [
            {"kind": "grey"},
            affine(np.eye(3), [0] * 3, 0.0, 1.0),
            affine(np.array([[-0.8, 0, 0], [0.1, 0, 0], [0.8, 0, 0]]), [0.9, 0.2, 0.1]),
        ],
        (0.7, 0.5, 0.1),
    ),
    # Separate Color's green, then Math Multiply Add clamped.
    "separate, clamp": (
        [affine(np.array([[0, 1, 0]] * 3), [0] * 3), affine(np.eye(3) * 1.3, [-0.1] * 3, 0.0, 1.0)],
        (0.2, 0.9, 0.4),
    ),
    "ramp": ([{"kind": "grey"}, {"kind": "ramp", "table": RAMP}], (0.3, 0.55, 0.1)),
    "constant ramp": ([{"kind": "grey"}, {"kind": "ramp", "table": RAMP, "interpolate": False}], (0.3, 0.55, 0.1)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_ops_apply_their_steps_in_order(case):
    ops, texel = CASES[case]
    expected = apply_reference(ops, texel)
    np.testing.assert_allclose(base_colour_of(texel, ops), np.maximum(expected, 0.0), rtol=2e-6, atol=1e-7)


def test_the_base_colour_is_never_negative():
    """A step below zero (a Subtract) gives black, as Cycles takes max(color, 0)."""
    colour = base_colour_of((0.2, 0.5, 0.9), [affine(np.eye(3), [-0.6] * 3)])
    assert colour[0] == 0.0 and colour[1] == 0.0
    np.testing.assert_allclose(colour[2], 0.3, rtol=1e-5)


def test_a_nan_from_terms_past_float_takes_the_clamp_s_low_end():
    """2 r - 2 g of texels at 3e38 is inf - inf: the step gives its clamp's low end (within
    the bounds the plan reads), not NaN."""
    colour = base_colour_of((3e38, 3e38, 3e38), [affine([[2.0, -2.0, 0.0]] * 3, [0.0] * 3, 0.25, 0.75)])
    np.testing.assert_allclose(colour, [0.25] * 3, rtol=1e-6)


def _left_out(alpha_texels, ops):
    vertices, indices, uvs = quad()
    job = make_job(
        vertices,
        indices,
        width=8,
        height=8,
        textures=[{"pixels": np.repeat(f32(alpha_texels)[None, :, None], 3, axis=2), "ops": ops}],
        factor_textures={"alpha": np.array([0], np.int32)},
        corner_uvs=uvs,
    )
    image, _ = render_image(job, 8, 8)
    assert np.isfinite(image).all()
    return job.stats()["left_out"]


SHADOWS = "transparent shadows: no material has alpha below 1"


@pytest.mark.parametrize(
    ("alpha_texels", "ops", "opaque"),
    [
        ([0.5, 0.75], [affine(np.eye(3) * 2.0, [0] * 3, 0.0, 1.0)], True),  # scaled past 1, clamped: opaque
        ([1.0, 1.0], [affine(-np.eye(3), [1.0] * 3)], False),  # inverted: clear
        ([1.0, 1.0], [{"kind": "grey"}], True),  # a grey 1 stays exactly 1
        ([0.0, 0.2], [{"kind": "grey"}, {"kind": "ramp", "table": np.ones((4, 3))}], True),
        (
            [0.0, 0.2],
            [{"kind": "grey"}, {"kind": "ramp", "table": np.linspace(1.0, 0.0, 4)[:, None].repeat(3, 1)}],
            False,
        ),
        ([3e38, 1.0], [affine(np.eye(3) * 1e10, [0] * 3)], False),  # past float: 0 there, which the bounds hold
    ],
)
def test_the_plan_reads_the_bounds_through_the_ops(alpha_texels, ops, opaque):
    assert (SHADOWS in _left_out(alpha_texels, ops)) == opaque


@pytest.mark.parametrize(
    ("ops", "message"),
    [
        ([{"kind": "gamma"}], r"\['kind'\] must be 'affine', 'grey' or 'ramp'"),
        ([{"matrix": np.eye(3)}], "must be a dict with a 'kind'"),
        ([{"kind": "affine", "matrix": np.eye(2), "offset": [0, 0, 0]}], r"\['matrix'\] must have 9 numbers"),
        ([{"kind": "affine", "matrix": np.eye(3), "offset": [np.nan, 0, 0]}], r"\['offset'\] must be finite"),
        ([affine(np.eye(3), [0] * 3, 1.0, 0.0)], r"\['low'\] must not exceed"),
        ([{"kind": "ramp", "table": np.ones((1, 3))}], r"\['table'\] must have shape \(N, 3\)"),
        ([{"kind": "ramp"}], "needs 'table'"),
    ],
)
def test_bad_ops_raise_value_error(ops, message):
    vertices, indices, _ = quad()
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, textures=[{"pixels": np.ones((1, 1, 3), np.float32), "ops": ops}])
