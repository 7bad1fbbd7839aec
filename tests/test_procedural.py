"""Procedural textures (native renderer, native/src/render/procedural.h): the Checker's
cells and colours, the Noise's range, colour channels and settings, their bounds in the
render plan, and validation. Their patterns are checked against Cycles itself in
test_blender_procedural.py."""

import numpy as np
import pytest
from render_inputs import make_job, render_image
from test_factor_textures import f32
from test_textures import SIZE, quad, render

COLOR1, COLOR2 = (0.9, 0.3, 0.1), (0.1, 0.4, 0.8)


def coords_of(uvs, z=0.25):
    """Corner coordinates (u, v, z) of the quad's UVs: the texture's point across the view."""
    return np.concatenate([uvs, np.full((len(uvs), 1), z, np.float32)], axis=1).astype(np.float32)


def base_colour(texture, samples=16):
    """The base colour the texture gives over the quad (its render over the untextured one)."""
    vertices, indices, uvs = quad()
    white = render(vertices, indices, samples=samples)
    textured = render(
        vertices,
        indices,
        samples=samples,
        textures=[texture | {"source": "coordinates"}],
        base_color_texture=np.array([0], np.int32),
        corner_coords=coords_of(uvs),
    )
    return textured / white


def checker_reference(x, y, z, scale):
    """Cycles' svm_checker on a grid of points."""
    parities = [np.abs(np.floor((c * scale + 1e-6) * 0.999999)).astype(int) % 2 for c in (x, y, z)]
    return ((parities[0] == parities[1]) == (parities[2] != 0)).astype(float)


def test_the_checker_gives_its_two_colours_in_cycles_cells():
    scale = 3.0
    ratio = base_colour({"kind": "checker", "color1": COLOR1, "color2": COLOR2, "scale": scale})
    centres = (np.arange(SIZE) + 0.5) / SIZE
    x, y = np.meshgrid(centres, centres, indexing="xy")
    f = checker_reference(x, y, np.full_like(x, 0.25), scale)
    # Pixels whose footprint crosses a cell edge average the two: those are left out.
    edges = np.arange(SIZE + 1) / SIZE * scale
    within = np.diff(np.floor(edges)) == 0
    inside = within[:, None] & within[None, :]
    expected = np.where(f[..., None] == 1.0, COLOR1, COLOR2)
    np.testing.assert_allclose(ratio[inside], expected[inside], rtol=1e-4)
    assert inside.mean() > 0.5


def test_the_checker_s_fac_is_its_cells():
    ratio = base_colour({"kind": "checker", "scale": 3.0, "output": "fac"})
    assert set(np.round(np.unique(ratio[..., 0]), 3)) >= {0.0, 1.0}


def test_noise_colour_channels_and_fac():
    """The Color output's red channel is the Fac; its other channels are other noises;
    normalized values lie around 1/2 within the bounds."""
    settings = {"kind": "noise", "scale": 4.0, "detail": 3.0, "roughness": 0.6, "distortion": 0.3}
    colour = base_colour(settings)
    fac = base_colour(settings | {"output": "fac"})
    np.testing.assert_allclose(colour[..., 0], fac[..., 0], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(fac[..., 0], fac[..., 1], rtol=1e-5, atol=1e-7)
    assert np.abs(colour[..., 1] - colour[..., 0]).mean() > 0.02
    assert 0.3 < fac.mean() < 0.7 and fac.std() > 0.03
    assert fac.min() >= 0.0 and fac.max() <= 1.0


def test_noise_settings_change_the_pattern():
    base = {"kind": "noise", "output": "fac", "scale": 4.0}
    reference = base_colour(base)
    for change in ({"scale": 6.0}, {"detail": 0.0}, {"roughness": 0.9}, {"lacunarity": 3.0}, {"distortion": 1.0}):
        assert np.abs(base_colour(base | change) - reference).mean() > 1e-3, change
    # Not normalized: the plain sum of octaves, centred on 0 (the base colour never below 0).
    plain = base_colour(base | {"normalize": False})
    assert plain.mean() < reference.mean() - 0.2


def test_a_linear_gradient_is_its_x_saturated():
    """Source coordinates (u, v, 1/4) moved to x = 2u - 0.5: the Linear gradient is that x,
    clamped to [0, 1] (pixel means over the quad's columns)."""
    transform = np.array([[2.0, 0, 0, -0.5], [0, 1, 0, 0], [0, 0, 1, 0]])
    ratio = base_colour({"kind": "gradient", "gradient": "linear", "transform": transform})
    columns = ratio[..., 0].mean(axis=0)
    x = 2.0 * (np.arange(SIZE) + 0.5) / SIZE - 0.5
    inside = (np.abs(x - 0.0) > 2.0 / SIZE) & (np.abs(x - 1.0) > 2.0 / SIZE)  # away from the kinks
    np.testing.assert_allclose(columns[inside], np.clip(x, 0.0, 1.0)[inside], atol=1e-3)


def test_voronoi_distances_and_colours():
    """F1 distances are positive, below F2's at every point, and within one cell's reach;
    the cells' colours lie in [0, 1] and differ from cell to cell."""
    settings = {"kind": "voronoi", "scale": 4.0, "output": "fac"}
    f1 = base_colour(settings)[..., 0]
    f2 = base_colour(settings | {"feature": "f2"})[..., 0]
    assert f1.min() >= 0.0 and f1.max() < 3.0**0.5
    assert (f2 >= f1 - 1e-5).all() and (f2 - f1).mean() > 0.05
    colour = base_colour({"kind": "voronoi", "scale": 4.0})
    assert colour.min() >= 0.0 and colour.max() <= 1.0 and colour.std() > 0.1


@pytest.mark.parametrize("noise_type", ["multifractal", "hybrid_multifractal", "ridged_multifractal", "hetero_terrain"])
def test_noise_types_vary_and_stay_finite(noise_type):
    """Each multifractal type gives a pattern (its colour channels differ), finite even at
    Detail 15 with a large Gain."""
    for settings in ({"detail": 3.5, "offset": 0.8, "gain": 1.5}, {"detail": 15.0, "offset": 1.0, "gain": 6.0}):
        colour = base_colour({"kind": "noise", "noise": noise_type, "scale": 3.0, "roughness": 0.6} | settings)
        assert np.isfinite(colour).all()
        assert colour.std() > 1e-3


def test_bricks_and_mortar():
    """Mortar of Fac 1 along the brick edges (rows 0.25 high, every other one offset by half
    a brick), Fac 0 inside; zero brick sizes give mortar everywhere, not NaN."""
    fac = base_colour({"kind": "brick", "output": "fac", "scale": 1.0, "mortar_size": 0.05, "mortar_smooth": 0.0})[
        ..., 0
    ]
    rows = fac.mean(axis=1)
    assert rows.max() > 0.95 and rows.min() < 0.5  # the mortar between rows, the bricks' middles
    assert 0.2 < fac.mean() < 0.8
    degenerate = base_colour({"kind": "brick", "output": "fac", "brick_width": 0.0, "row_height": 0.0})
    assert np.isfinite(degenerate).all()


@pytest.mark.parametrize(
    "texture",
    [
        {"kind": "voronoi", "metric": "minkowski", "exponent": 0.01, "normalize": True},
        {"kind": "voronoi", "metric": "minkowski", "exponent": 0.0},
        {"kind": "voronoi", "metric": "minkowski", "exponent": -1.0, "detail": 3.0},
        {"kind": "wave", "profile": "tri", "scale": 5e6},
    ],
)
def test_hard_pattern_settings_give_finite_values(texture):
    """Settings Blender allows that take a pattern past float (a Minkowski exponent at or
    below 0, a triangle wave at phases past 2^23) render finite values."""
    assert np.isfinite(base_colour(texture | {"output": "fac"})).all()
    assert np.isfinite(base_colour(texture)).all()


def test_2d_noise_ignores_z():
    """2D noise reads x and y alone: the same at any z, and unlike the 3D noise there."""
    vertices, indices, uvs = quad()
    white = render(vertices, indices, samples=4)

    def at_z(z, dimensions):
        texture = {"kind": "noise", "source": "coordinates", "dimensions": dimensions, "distortion": 0.4}
        image = render(
            vertices,
            indices,
            samples=4,
            textures=[texture],
            base_color_texture=np.array([0], np.int32),
            corner_coords=coords_of(uvs, z),
        )
        return image / white

    np.testing.assert_array_equal(at_z(0.25, 2), at_z(3.75, 2))
    assert np.abs(at_z(0.25, 3) - at_z(3.75, 3)).mean() > 0.01


def _left_out(texture):
    vertices, indices, uvs = quad()
    job = make_job(
        vertices,
        indices,
        width=8,
        height=8,
        textures=[texture | {"source": "coordinates"}],
        factor_textures={"alpha": np.array([0], np.int32)},
        corner_coords=coords_of(uvs),
    )
    render_image(job, 8, 8)
    return job.stats()["left_out"]


SHADOWS = "transparent shadows: no material has alpha below 1"


def test_the_plan_reads_a_pattern_s_range():
    """Alpha from a checker of two opaque colours is opaque everywhere; from a noise, not."""
    assert SHADOWS in _left_out({"kind": "checker", "color1": (1, 1, 1), "color2": (1, 1, 1)})
    assert SHADOWS not in _left_out({"kind": "checker"})
    assert SHADOWS not in _left_out({"kind": "noise", "output": "fac"})


@pytest.mark.parametrize(
    ("texture", "message"),
    [
        ({"kind": "magic"}, r"\['kind'\] must be 'image', 'checker', 'noise'"),
        ({"kind": "brick", "offset_frequency": -1}, r"\['offset_frequency'\] must lie in \[0, 1000\]"),
        ({"kind": "brick", "mortar": (np.inf, 0, 0)}, r"\['mortar'\] must be finite"),
        ({"kind": "noise", "noise": "perlin"}, r"\['noise'\] must be 'fbm', 'multifractal'"),
        ({"kind": "noise", "dimensions": 4}, r"\['dimensions'\] must be 2 or 3"),
        ({"kind": "wave", "wave": "spiral"}, r"\['wave'\] must be 'bands' or 'rings'"),
        ({"kind": "wave", "direction": "spherical"}, r"\['direction'\] must be 'x', 'y', 'z' or 'diagonal'"),
        ({"kind": "wave", "profile": "square"}, r"\['profile'\] must be 'sin', 'saw' or 'tri'"),
        ({"kind": "gradient", "gradient": "conical"}, r"\['gradient'\] must be 'linear'"),
        ({"kind": "voronoi", "feature": "smooth_f1"}, r"\['feature'\] must be 'f1' or 'f2'"),
        ({"kind": "voronoi", "metric": "cosine"}, r"\['metric'\] must be 'euclidean'"),
        ({"kind": "noise", "output": "alpha"}, r"\['output'\] must be 'color' or 'fac'"),
        ({"kind": "noise", "scale": np.inf}, r"\['scale'\] must be finite"),
        ({"kind": "checker", "color1": (np.nan, 0, 0)}, r"\['color1'\] must be finite"),
    ],
)
def test_bad_procedural_textures_raise_value_error(texture, message):
    vertices, indices, _ = quad()
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, textures=[texture], base_color_texture=np.array([0], np.int32))


def test_huge_coordinates_stay_finite():
    vertices, indices, uvs = quad()
    for scale in (1e30, 3e38):
        job = make_job(
            vertices,
            indices,
            width=8,
            height=8,
            samples=2,
            textures=[{"kind": "noise", "source": "coordinates", "scale": scale, "distortion": 2.0}],
            base_color_texture=np.array([0], np.int32),
            corner_coords=coords_of(uvs) * f32(1e8),
        )
        assert np.isfinite(render_image(job, 8, 8)[0]).all()
