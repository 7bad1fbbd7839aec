"""Image textures on the factor inputs Roughness, Metallic and Alpha (native renderer):
the value a texture gives at a hit replaces the input there (its grey value, or the
luminance of a colour, as Blender converts a colour linked to a factor socket), the
render plan asks the textures' bounds what the scene needs, and an emitter whose alpha
is textured is sampled where it emits."""

import math

import numpy as np
import pytest
from meshes import merge
from render_inputs import make_job, mean_and_standard_error, ortho_down_camera, render_image
from test_coupled import render_showcase, showcase
from test_emitters import HALF, HEIGHT, SHEET, _quad
from test_textures import SIZE, SUB, bilinear, quad

# Rec. 709 luminance (native kLuminanceWeights): Blender's colour-to-float conversion.
LUMINANCE = np.array([0.2126729, 0.7151522, 0.0721750], np.float32)


def f32(values):
    return np.array(values, np.float32)


def grey(value):
    """A 1 x 1 texture of one grey value."""
    return {"pixels": np.full((1, 1, 3), value, np.float32)}


def texel_centre_uvs(triangles):
    """Every corner at (0.5, 0.5): a 1 x 1 texture's texel centre, where the lookup takes
    the texel with weight exactly 1, so the texture gives its value exactly."""
    return np.full((3 * triangles, 2), 0.5, np.float32)


# The showcase with rough lobes, a specular layer and a half-transparent box (as in
# test_materials' ROUGH_AND_ALPHA), and metallic other than SHOWCASE_MATERIALS' (the
# textured render leaves those constants, so only the textures can give these).
ROUGHNESS = [0.0, 0.4, 0.3, 0.3, 0.0]
METALLIC = [0.0, 0.75, 0.0, 0.5, 0.0]
TRANSMISSION = [0.0, 0.0, 1.0, 0.25, 0.0]
ALPHA = [1.0, 1.0, 1.0, 0.5, 1.0]
SPECULAR_LEVEL = f32([0.5, 0.0, 0.0, 0.5, 0.0])


def test_uniform_factor_textures_render_bit_for_bit_as_their_values():
    """Each material's roughness, metallic, transmission and alpha from 1 x 1 textures of the
    values it had as constants (the inputs left at their defaults): the same image bit for
    bit, every strategy alike, and the same plan."""
    reference, reference_stats = render_showcase(
        "coupled",
        roughness=f32(ROUGHNESS),
        metallic=METALLIC,
        transmission=TRANSMISSION,
        alpha=f32(ALPHA),
        specular_ior_level=SPECULAR_LEVEL,
    )
    assert not np.array_equal(
        reference,
        render_showcase("coupled", roughness=f32(ROUGHNESS), alpha=f32(ALPHA), specular_ior_level=SPECULAR_LEVEL)[0],
    )
    values = sorted(set(ROUGHNESS + METALLIC + TRANSMISSION + ALPHA))
    textures = [grey(v) for v in values]

    def indices(column):
        return np.array([values.index(v) for v in column], np.int32)

    factor_textures = {
        "roughness": indices(ROUGHNESS),
        "metallic": indices(METALLIC),
        "transmission": indices(TRANSMISSION),
        "alpha": indices(ALPHA),
    }
    triangles = len(showcase()[1])
    for strategy in ("coupled", "bsp"):
        image, stats = render_showcase(
            strategy,
            specular_ior_level=SPECULAR_LEVEL,
            textures=textures,
            factor_textures=factor_textures,
            corner_uvs=texel_centre_uvs(triangles),
        )
        assert np.array_equal(image, reference), strategy
        if strategy == "coupled":
            assert stats["left_out"] == reference_stats["left_out"]


def test_alpha_texture_covers_the_film_by_its_value_at_each_point(rng):
    """A quad over an empty sky with a transparent film: each pixel's alpha is the
    texture's mean over the pixel (bilinear, Blender's texel centres), as the base
    colour's texture is looked up."""
    vertices, indices, uvs = quad()
    texels = rng.uniform(0.0, 1.0, size=(5, 7, 1)).astype(np.float32).repeat(3, axis=2)
    job = make_job(
        vertices,
        indices,
        width=SIZE,
        height=SIZE,
        world_color=(0, 0, 0),
        samples=64,
        transparent_background=True,
        textures=[{"pixels": texels}],
        factor_textures={"alpha": np.array([0], np.int32)},
        corner_uvs=uvs,
    )
    alpha = render_image(job, SIZE, SIZE)[0][..., 3].astype(np.float64)
    centres = (np.arange(SIZE * SUB) + 0.5) / (SIZE * SUB)
    u, v = np.meshgrid(centres, centres, indexing="xy")
    expected = bilinear(texels.astype(np.float64), u, v, "repeat")[..., 0]
    expected = expected.reshape(SIZE, SUB, SIZE, SUB).mean(axis=(1, 3))
    np.testing.assert_allclose(alpha, expected, atol=0.003)  # measured: at most 0.0007
    assert np.abs(alpha - expected).mean() < 3e-4  # measured: 7e-5


def test_a_colour_texture_on_a_factor_reads_its_luminance():
    """An RGB texture on Roughness and Metallic gives the luminance of its colour: the
    render equals the one with those values as constants."""
    colour = f32([0.9, 0.2, 0.5])
    value = float(colour[0] * LUMINANCE[0] + colour[1] * LUMINANCE[1] + colour[2] * LUMINANCE[2])
    vertices, indices, _ = quad()
    common = {"width": 16, "height": 16, "samples": 16, "world_color": (0.2, 0.2, 0.2), "max_depth": 1}
    constant = make_job(vertices, indices, roughness=f32([value]), metallic=f32([value]), **common)
    textured = make_job(
        vertices,
        indices,
        textures=[{"pixels": np.broadcast_to(colour, (1, 1, 3)).copy()}],
        factor_textures={"roughness": np.array([0], np.int32), "metallic": np.array([0], np.int32)},
        corner_uvs=texel_centre_uvs(len(indices)),
        **common,
    )
    a, b = render_image(constant, 16, 16)[0], render_image(textured, 16, 16)[0]
    assert a[..., :3].mean() > 0.01
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)


def test_the_plan_asks_the_textures_bounds():
    """Half-metal, alpha 1 and roughness 0 as constants, but textures that reach below 1
    and above 0:
    the plan traces transparent shadows and fills the metal albedo table; textures that
    stay at 1 and 0 need neither."""
    vertices, indices, uvs = quad()

    def left_out(alpha_texels, roughness_texels):
        job = make_job(
            vertices,
            indices,
            width=8,
            height=8,
            metallic=f32([0.5]),  # a diffuse base too: shadow rays are traced
            multiscatter=[True],
            textures=[
                {"pixels": np.repeat(f32(alpha_texels)[None, :, None], 3, axis=2)},
                {"pixels": np.repeat(f32(roughness_texels)[None, :, None], 3, axis=2)},
            ],
            factor_textures={"alpha": np.array([0], np.int32), "roughness": np.array([1], np.int32)},
            corner_uvs=uvs,
        )
        render_image(job, 8, 8)
        return job.stats()["left_out"]

    shadows = "transparent shadows: no material has alpha below 1"
    table = "metal albedo table: no rough metal or specular layer with Multiscatter GGX"
    needed = left_out([1.0, 0.25], [0.0, 0.5])
    assert shadows not in needed and table not in needed
    not_needed = left_out([1.0, 1.0], [0.0, 0.0])
    assert shadows in not_needed and table in not_needed


def test_the_plan_finds_a_property_at_a_mixed_corner_of_the_bounds():
    """Constants metallic 1 and alpha 0 have no diffuse base, hence no specular layer over
    one; textures reaching metallic 0 and alpha 1 together (one factor low, the other
    high) do, and the plan fills the layer's table. A colour texture's bound is its
    luminance's: roughness from a blue-only image stays below 0.08, so a rough lobe and
    the metal table need its larger bound."""
    vertices, indices, uvs = quad()

    def left_out(**options):
        job = make_job(vertices, indices, width=8, height=8, corner_uvs=uvs, **options)
        render_image(job, 8, 8)
        return job.stats()["left_out"]

    layer = "specular layer table: no diffuse base under a specular layer"
    ramp = {"pixels": np.repeat(f32([0.0, 1.0])[None, :, None], 3, axis=2)}
    constants = {"metallic": f32([1.0]), "alpha": f32([0.0]), "specular_ior_level": f32([0.5])}
    assert layer in left_out(**constants)
    assert layer not in left_out(
        textures=[ramp],
        factor_textures={"metallic": np.array([0], np.int32), "alpha": np.array([0], np.int32)},
        **constants,
    )
    table = "metal albedo table: no rough metal or specular layer with Multiscatter GGX"
    blue = {"pixels": np.broadcast_to(f32([0.0, 0.0, 1.0]), (1, 2, 3)).copy()}  # luminance 0.072
    metal = {"metallic": f32([1.0]), "multiscatter": [True], "textures": [blue]}
    assert table not in left_out(factor_textures={"roughness": np.array([0], np.int32)}, **metal)
    # 0.072^4 = 2.7e-5 is rough; a Non-Color blue of 0.001 (1e-12 after ^4) is not.
    dim = {"pixels": np.broadcast_to(f32([0.0, 0.0, 0.001]), (1, 2, 3)).copy()}
    assert table in left_out(factor_textures={"roughness": np.array([0], np.int32)}, **(metal | {"textures": [dim]}))


def _emitter_with_alpha_texture(seed, sampled, textured="alpha", emission=2.0, texels=(1.0, 0.0), samples=256):
    """The sheet under an emissive quad whose alpha (or, `textured` "emission", emission
    colour, or "emission_strength", its strength) is 1 on its left and 0 on its right (a
    2 x 1 texture of `texels`, Extend: a ramp between the texel centres), lit by one GI
    bounce and, when `sampled`, by emitter sampling."""
    emitter = _quad(HEIGHT, HALF, 0.0)
    vertices, indices = merge([SHEET, emitter])
    corner = (emitter[0][:, :2] + HALF) / (2 * HALF)
    uvs = np.concatenate([np.zeros((3 * len(SHEET[1]), 2), np.float32), corner[emitter[1].reshape(-1)]])
    image = np.repeat(f32(texels)[None, :, None], 3, axis=2)
    texture = np.array([-1, 0], np.int32)
    inputs = {
        "alpha": {"factor_textures": {"alpha": texture}},
        "emission": {"emission_texture": texture},
        "emission_strength": {"factor_textures": {"emission_strength": texture}},
        None: {},
    }[textured]
    job = make_job(
        vertices,
        indices,
        8,
        8,
        camera=ortho_down_camera(half_size=1.5),
        world_color=(0.0, 0.0, 0.0),
        lights=[],
        base_colors=[(1.0, 1.0, 1.0), (0.0, 0.0, 0.0)],
        triangle_material=np.repeat(np.array([0, 1], np.uint32), [len(SHEET[1]), len(emitter[1])]),
        emission=f32([(0.0, 0.0, 0.0), (emission,) * 3]),
        emission_sampling=[sampled, sampled],
        textures=[{"pixels": image, "extension": "extend"}],
        corner_uvs=uvs.astype(np.float32),
        gi_bounces=1,
        samples=samples,
        seed=seed,
        **inputs,
    )
    return render_image(job, 8, 8)[0][..., :3], job.stats()


def _assert_sampled_light_matches_found(textured):
    """The textured emitter sampled lights the sheet as the bounces that hit it find it
    (emission sampling off), over 6 seeds within 4.5 standard errors; and the sheet is
    brighter under the emitting half."""
    sampled = [_emitter_with_alpha_texture(seed, True, textured)[0].mean() for seed in range(6)]
    found = [_emitter_with_alpha_texture(seed, False, textured)[0].mean() for seed in range(6)]
    image, stats = _emitter_with_alpha_texture(0, True, textured)
    assert stats["emitter_triangles"] == 2
    mean_s, error_s = mean_and_standard_error(sampled)
    mean_f, error_f = mean_and_standard_error(found)
    assert mean_s > 0.01
    assert abs(mean_s - mean_f) < 4.5 * math.hypot(error_s, error_f) + 1e-4 * mean_f
    # The emitter's left half emits; the camera looks down, so image x grows with world x.
    assert image[:, :3].mean() > 1.5 * image[:, -3:].mean()


def test_an_emitter_with_an_alpha_texture_is_sampled_where_it_emits():
    """Its triangles are drawn by the power of their largest alpha and each sample takes
    the alpha at its point, so sampled and found by bounces it gives the same light."""
    _assert_sampled_light_matches_found("alpha")


def test_an_emitter_with_an_emission_texture_is_sampled_where_it_emits():
    """As for the alpha texture above, with the Emission Color from the texture (which
    multiplies the emission: here the strength) instead."""
    _assert_sampled_light_matches_found("emission")


def test_a_uniform_emission_texture_emits_as_its_colour_times_the_strength():
    """A 1 x 1 texture of 0.3 on the Emission Color with strength 2 renders bit for bit as the
    emission 0.3 * 2 (as float32 products), sampled or not."""
    colour = np.float32(0.3)
    for sampled in (True, False):
        textured, _ = _emitter_with_alpha_texture(0, sampled, "emission", texels=(colour, colour), samples=16)
        plain, _ = _emitter_with_alpha_texture(
            0, sampled, None, emission=float(colour * np.float32(2.0)), texels=(colour, colour), samples=16
        )
        assert textured.mean() > 0.0 and np.array_equal(textured, plain), sampled


def test_an_emitter_with_an_emission_strength_texture_is_sampled_where_it_emits():
    """As for the alpha texture above, with the Emission Strength from the texture."""
    _assert_sampled_light_matches_found("emission_strength")


def test_a_uniform_emission_strength_texture_multiplies_the_emission():
    """A 1 x 1 texture of 3 on the Emission Strength over emission 0.25 renders bit for bit
    as the emission 0.25 * 3, sampled or not."""
    for sampled in (True, False):
        textured, _ = _emitter_with_alpha_texture(
            0, sampled, "emission_strength", emission=0.25, texels=(3.0, 3.0), samples=16
        )
        plain, _ = _emitter_with_alpha_texture(0, sampled, None, emission=0.75, texels=(3.0, 3.0), samples=16)
        assert textured.mean() > 0.0 and np.array_equal(textured, plain), sampled


def test_uniform_ior_and_specular_level_textures_render_as_their_values():
    """The showcase's IOR and Specular IOR Level from 1 x 1 textures of the values it has as
    constants: the same image bit for bit (the specular layer made from them at each hit),
    and the same plan; an IOR texel below 1 reads as 1, as the constant is clamped."""
    iors = [1.6, 1.33, 1.5, 2.2, 1.45]
    levels = [0.5, 0.3, 0.0, 0.8, 0.0]
    common = {"roughness": f32(ROUGHNESS), "alpha": f32(ALPHA)}
    reference, reference_stats = render_showcase("coupled", ior=iors, specular_ior_level=f32(levels), **common)
    values = sorted(set(iors + levels))
    textures = [grey(v) for v in values]
    triangles = len(showcase()[1])
    image, stats = render_showcase(
        "coupled",
        textures=textures,
        factor_textures={
            "ior": np.array([values.index(v) for v in iors], np.int32),
            "specular_ior_level": np.array([values.index(v) for v in levels], np.int32),
        },
        corner_uvs=texel_centre_uvs(triangles),
        **common,
    )
    assert np.array_equal(image, reference)
    assert stats["left_out"] == reference_stats["left_out"]


@pytest.mark.parametrize(
    ("factor_textures", "message"),
    [
        ({"gloss": np.array([0], np.int32)}, "keys must be 'roughness', 'metallic', 'transmission', 'alpha', 'ior'"),
        ({"alpha": np.array([3], np.int32)}, r"factor_textures\['alpha'\]\[0\] must be -1 or an index"),
        ({"roughness": np.array([0.5], np.float32)}, r"factor_textures\['roughness'\]\[0\] must be -1 or an index"),
        ([np.array([0], np.int32)], "must be a dict"),
    ],
)
def test_bad_factor_textures_raise_value_error(factor_textures, message):
    vertices, indices, uvs = quad()
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, textures=[grey(0.5)], factor_textures=factor_textures, corner_uvs=uvs)
