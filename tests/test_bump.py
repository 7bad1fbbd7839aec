"""Bump nodes (native renderer, ShadingInputs::bumped_normal): the shading normal tilted by
the slope of a height texture, Distance world units per unit of height, mixed back toward
the surface's normal by Strength, negated by Invert, as Cycles' svm_node_set_bump gives it
in the limit of its finite differences; validation of bad input. A flat 4 x 4 quad seen
from above (or below) through the normal pass."""

import numpy as np
import pytest
from render_inputs import make_job, render_with_passes
from test_normal_maps import camera_over_quad, encoded, f32, normal_map_inputs
from test_textures import quad

SIZE = 16
TEXELS = 8


def ramp(slope_u, slope_v=0.0):
    """Heights h = slope_u u + slope_v v at the texel centres of a TEXELS² image: between
    the first and last centres the bilinear lookup gives exactly that plane."""
    centres = (np.arange(TEXELS) + 0.5) / TEXELS
    u, v = np.meshgrid(centres, centres, indexing="xy")
    h = slope_u * u + slope_v * v
    return np.repeat(h[..., None], 3, axis=2).astype(np.float32)


def bump_inputs(indices, uvs, heights, distance, strength=1.0):
    return {
        "textures": [{"pixels": heights, "extension": "extend"}],
        "bump": {"texture": np.array([0], np.int32), "strength": f32([strength]), "distance": f32([distance])},
        "corner_uvs": uvs,
    }


def normal_pass(options, from_below=False):
    """The normal pass over the quad's interior pixels (away from the ramp's flat edges)."""
    vertices, indices, uvs = quad()
    job = make_job(
        vertices,
        indices,
        SIZE,
        SIZE,
        camera=camera_over_quad(from_below),
        world_color=(0.2, 0.2, 0.2),
        samples=4,
        passes=("normal",),
        **options(indices, uvs),
    )
    _, passes, _ = render_with_passes(job, SIZE, SIZE)
    inner = slice(SIZE // 4, 3 * SIZE // 4)
    return passes["normal"][inner, inner].reshape(-1, 3).astype(np.float64)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


# The quad spans 4 m per unit of UV: a slope of s per UV is s / 4 per metre.
METRES_PER_UV = 4.0


@pytest.mark.parametrize(("slope_u", "slope_v", "distance"), [(2.0, 0.0, 0.5), (0.0, 1.5, 0.8), (1.0, -2.0, 0.3)])
def test_a_height_ramp_tilts_the_normal_against_its_slope(slope_u, slope_v, distance):
    """A plane of heights: the normal is (-d dh/dx, -d dh/dy, 1), normalized, everywhere
    inside the ramp."""
    normals = normal_pass(lambda i, uv: bump_inputs(i, uv, ramp(slope_u, slope_v), distance))
    expected = unit([-distance * slope_u / METRES_PER_UV, -distance * slope_v / METRES_PER_UV, 1.0])
    np.testing.assert_allclose(normals, np.broadcast_to(expected, normals.shape), atol=2e-5)


def test_strength_mixes_back_toward_the_surface_s_normal_and_invert_turns_the_tilt():
    slope, distance = 2.0, 0.5
    tilted = unit([-distance * slope / METRES_PER_UV, 0.0, 1.0])
    half = normal_pass(lambda i, uv: bump_inputs(i, uv, ramp(slope), distance, strength=0.5))
    np.testing.assert_allclose(half, np.broadcast_to(unit(0.5 * tilted + [0, 0, 0.5]), half.shape), atol=2e-5)
    none = normal_pass(lambda i, uv: bump_inputs(i, uv, ramp(slope), distance, strength=0.0))
    np.testing.assert_allclose(none, np.broadcast_to([0.0, 0.0, 1.0], none.shape), atol=1e-6)
    inverted = normal_pass(lambda i, uv: bump_inputs(i, uv, ramp(slope), -distance))
    np.testing.assert_allclose(inverted, np.broadcast_to(tilted * [-1, 1, 1], inverted.shape), atol=2e-5)


def test_a_back_face_takes_the_front_s_bumped_normal_negated():
    """Seen from below, the normal facing the camera is the front's bumped normal negated,
    as a normal map's is (Cycles: the bump seen from behind, measured against it in
    test_blender_textures)."""
    slope, distance = 2.0, 0.5
    normals = normal_pass(lambda i, uv: bump_inputs(i, uv, ramp(slope), distance), from_below=True)
    expected = -unit([-distance * slope / METRES_PER_UV, 0.0, 1.0])
    np.testing.assert_allclose(normals, np.broadcast_to(expected, normals.shape), atol=2e-5)


def test_uvs_of_no_area_leave_the_normal_as_it_was():
    def options(indices, uvs):
        return bump_inputs(indices, np.full_like(uvs, 0.3), ramp(2.0), 0.5)

    normals = normal_pass(options)
    np.testing.assert_array_equal(normals, np.broadcast_to([0.0, 0.0, 1.0], normals.shape))


def test_a_bump_over_a_normal_map_tilts_the_mapped_normal():
    """The Bump's Normal from a Normal Map: the bump's slope acts about the mapped normal."""
    tilt = np.array([np.sin(0.3), 0.0, np.cos(0.3)])

    def options(indices, uvs):
        mapped = normal_map_inputs(indices, uvs, encoded(tilt))
        heights = {"pixels": ramp(0.0, 2.0), "extension": "extend"}
        return mapped | {
            "textures": [*mapped["textures"], heights],
            "bump": {"texture": np.array([1], np.int32), "distance": f32([0.5])},
        }

    normals = normal_pass(options)
    # Cycles' formula about N = tilt, with dP/du = (4, 0, 0), dP/dv = (0, 4, 0), h_v = 2.
    du, dv, n = np.array([4.0, 0, 0]), np.array([0, 4.0, 0]), unit(tilt)
    rx, ry = np.cross(dv, n), np.cross(n, du)
    det = du @ rx
    expected = unit(abs(det) * n - 0.5 * np.sign(det) * (0.0 * rx + 2.0 * ry))
    np.testing.assert_allclose(normals, np.broadcast_to(expected, normals.shape), atol=2e-5)
    assert expected[1] < -0.1  # the bump did tilt it


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"bump": {"height": np.array([0], np.int32)}}, r"keys must be 'texture', 'strength' or 'distance'"),
        ({"bump": {"distance": f32([1.0])}}, r"needs 'texture'"),
        ({"bump": np.array([0], np.int32)}, "must be a dict"),
        ({"bump": {"texture": np.array([3], np.int32)}}, r"bump\['texture'\]\[0\] must be -1 or an index"),
        ({"bump": {"texture": np.array([0], np.int32), "strength": f32([-0.5])}}, r"must be finite and >= 0"),
        ({"bump": {"texture": np.array([0], np.int32), "distance": f32([np.inf])}}, "must be finite"),
    ],
)
def test_bad_bump_input_raises_value_error(kwargs, message):
    vertices, indices, _ = quad()
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, textures=[{"pixels": np.ones((1, 1, 3), np.float32)}], **kwargs)
