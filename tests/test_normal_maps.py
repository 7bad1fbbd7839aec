"""Tangent-space normal maps (native renderer, native/src/render/normal_map.h): the map's
colour read as a direction in the frame of the corner tangents, the bitangent's sign and
the normal, scaled by Strength as Blender's Normal Map node does, the result negated on
back faces, and the diffuse light faded by Cycles' bump shadowing. A flat quad under a
sun, its Lambert shading against the cosine of the mapped normal times that shadowing;
validation of bad input."""

import math

import numpy as np
import pytest
from render_inputs import make_job, ortho_down_camera, render_image, render_with_passes
from test_textures import quad

SIZE = 8
TILT = math.radians(30.0)


def f32(values):
    return np.array(values, np.float32)


def encoded(direction):
    """The colour of a normal map texel for a tangent-space direction: (d + 1) / 2."""
    return (np.asarray(direction, np.float64) + 1.0) / 2.0


def mapped_normal(direction, strength):
    """Blender's Normal Map node on a flat frame (T = x, B = y, N = z): tangential part
    times Strength, normal part mixed from 1 toward the map's by Strength (clamped)."""
    x, y, z = direction
    n = np.array([strength * x, strength * y, 1.0 + (z - 1.0) * min(max(strength, 0.0), 1.0)])
    return n / np.linalg.norm(n)


def bump_shadowing(smooth, mapped, toward, soften=True):
    """Cycles' bump_shadowing_term for a diffuse lobe: no light the map and the smooth
    normal put on different sides, and (with Bump Map Correction) GGX's shadowing at the
    smooth normal's cosine for a microsurface of alpha^2 = tan^2(tilt) / 8."""
    cos_si, cos_sn = float(np.dot(smooth, toward)), float(np.dot(smooth, mapped))
    if cos_si * cos_sn * float(np.dot(mapped, toward)) < 0.0:
        return 0.0
    if not soften or abs(cos_sn) >= 1.0:
        return 1.0
    alpha2 = min(0.125 * (1.0 / cos_sn**2 - 1.0), 1.0)
    tan2 = (1.0 - cos_si**2) / cos_si**2
    return 1.0 / (1.0 + 0.5 * (math.sqrt(1.0 + alpha2 * tan2) - 1.0))


def expected_ratio(direction, strength, toward, sign=1.0):
    """The mapped quad's shading over the plain one's, on the quad's front (z up)."""
    mapped = mapped_normal(direction, strength) * np.array([1.0, sign, 1.0])
    up = np.array([0.0, 0.0, 1.0])
    return float(mapped @ toward) / float(up @ toward) * bump_shadowing(up, mapped, toward)


def sun(toward):
    """A sun of 3 W/m^2 whose light comes from direction `toward` (unit)."""
    return {
        "type": ["sun"],
        "position": f32([(0.0, 0.0, 0.0)]),
        "color": f32([(3.0, 3.0, 3.0)]),
        "direction": f32([-np.asarray(toward, np.float32)]),
    }


def normal_map_inputs(indices, uvs, texel, strength=1.0, sign=1.0, tangents=None):
    """RenderJob inputs of a 1 x 1 normal map of colour `texel` on the quad, in the frame of
    its UVs (x + 2) / 4, (y + 2) / 4: tangent +x, bitangent sign * (z x x) = sign * y (or
    `tangents`, (3T, 6))."""
    if tangents is None:
        tangents = np.tile(f32([1.0, 0.0, 0.0, 0.0, sign, 0.0]), (3 * len(indices), 1))
    return {
        "textures": [{"pixels": np.asarray(texel, np.float32).reshape(1, 1, 3)}],
        "normal_map": {"texture": np.array([0], np.int32), "strength": f32([strength])},
        "corner_tangents": tangents,
        "corner_uvs": uvs,
    }


def camera_over_quad(from_below=False):
    """The orthographic camera looking down at the quad, or up at its back from below."""
    if not from_below:
        return ortho_down_camera()
    camera = ortho_down_camera(center=(0.0, 0.0, -10.0))
    camera["back"] = f32([0, 0, -1])
    camera["up"] = f32([0, -1, 0])
    return camera


def render(toward, texel=None, strength=1.0, sign=1.0, from_below=False, soften=True):
    """The quad's mean radiance under a sun from `toward`, seen from above (or below), with
    a 1 x 1 normal map of colour `texel` (None: no map); `soften`: Bump Map Correction."""
    vertices, indices, uvs = quad()
    options = {}
    if texel is not None:
        options = normal_map_inputs(indices, uvs, texel, strength, sign) | {"bump_map_correction": [soften]}
    camera = camera_over_quad(from_below)
    job = make_job(
        vertices,
        indices,
        SIZE,
        SIZE,
        camera=camera,
        albedo=(0.5, 0.5, 0.5),
        lights=sun(toward),
        world_color=(0.0, 0.0, 0.0),
        samples=4,
        **options,
    )
    return float(render_image(job, SIZE, SIZE)[0][..., 0].mean())


LIGHT = np.array([math.sin(math.radians(50.0)), 0.0, math.cos(math.radians(50.0))])


@pytest.mark.parametrize("strength", [1.0, 0.5, 2.0, 0.0])
def test_a_tilted_normal_map_shades_by_the_cosine_of_its_normal(strength):
    """A map tilting the normal 30 degrees toward +x (the tangent), under a sun 50 degrees
    from the zenith toward +x: the shading scales by cos(mapped normal, light) / cos(zenith,
    light) and by the bump shadowing, for every Strength (0: the surface's own normal)."""
    tilt = (math.sin(TILT), 0.0, math.cos(TILT))
    flat = render(LIGHT)
    mapped = render(LIGHT, encoded(tilt), strength)
    assert flat > 0.0
    assert mapped / flat == pytest.approx(expected_ratio(tilt, strength, LIGHT), rel=1e-5)


def test_without_bump_map_correction_the_light_is_not_faded():
    """Bump Map Correction off: the bare cosine of the mapped normal (the shadowing's fade is
    part of the correction); on, the fade darkens the tilted surface (measured 1-4 % at
    this tilt against Cycles before the fade was modelled)."""
    tilt = (math.sin(TILT), 0.0, math.cos(TILT))
    flat = render(LIGHT)
    bare = render(LIGHT, encoded(tilt), soften=False)
    assert bare / flat == pytest.approx(float(mapped_normal(tilt, 1.0) @ LIGHT) / float(LIGHT[2]), rel=1e-5)
    assert render(LIGHT, encoded(tilt)) < 0.99 * bare


def test_the_flat_colour_leaves_the_shading_as_it_was():
    assert render(LIGHT, encoded((0.0, 0.0, 1.0))) == pytest.approx(render(LIGHT), rel=1e-6)


def test_the_bitangent_sign_turns_the_map_s_y_axis():
    """A map tilting toward +y (the bitangent) under a sun from +y: with sign +1 the normal
    leans toward the light, with -1 away from it."""
    toward = np.array([0.0, math.sin(math.radians(50.0)), math.cos(math.radians(50.0))])
    tilt = (0.0, math.sin(TILT), math.cos(TILT))
    flat = render(toward)
    toward_light = render(toward, encoded(tilt), sign=1.0) / flat
    away = render(toward, encoded(tilt), sign=-1.0) / flat
    assert toward_light == pytest.approx(expected_ratio(tilt, 1.0, toward, sign=1.0), rel=1e-5)
    assert away == pytest.approx(expected_ratio(tilt, 1.0, toward, sign=-1.0), rel=1e-5)
    assert toward_light > 1.0 > away


def test_a_back_face_takes_the_mapped_normal_negated():
    """Seen and lit from below, the quad's back face: the mapped normal is negated (as in
    Cycles), so its tilt toward +x becomes one toward -x there, and a sun from below at +x
    sees it leaning away."""
    below = np.array([LIGHT[0], 0.0, -LIGHT[2]])
    tilt = (math.sin(TILT), 0.0, math.cos(TILT))
    flat = render(below, from_below=True)
    mapped = render(below, encoded(tilt), from_below=True)
    # On the back the frame is mirrored through the plane: as the front's map tilted to -x.
    mirrored = (-tilt[0], 0.0, tilt[2])
    assert flat > 0.0
    assert mapped / flat == pytest.approx(expected_ratio(mirrored, 1.0, LIGHT), rel=1e-5)
    assert mapped < flat


def test_ao_light_fades_by_the_shadowing_and_the_ao_pass_does_not():
    """Lit by the world through AO rays, a tilted map's surface takes the shadowing on each
    ray as light samples do (darker than the flat map by it), while the AO pass, the
    surface's own occlusion, is the same with and without the map."""

    def ao(texel):
        vertices, indices, uvs = quad()
        job = make_job(
            vertices,
            indices,
            SIZE,
            SIZE,
            albedo=(0.5, 0.5, 0.5),
            lights=[],
            world_color=(1.0, 1.0, 1.0),
            samples=64,
            ao_samples=4,
            passes=("ao",),
            **normal_map_inputs(indices, uvs, texel),
        )
        image, passes, _ = render_with_passes(job, SIZE, SIZE)
        return float(image[..., 0].mean()), passes["ao"]

    flat, flat_pass = ao(encoded((0.0, 0.0, 1.0)))
    tilted, tilted_pass = ao(encoded((math.sin(2 * TILT), 0.0, math.cos(2 * TILT))))
    assert flat == pytest.approx(0.5, rel=1e-3)  # an open sky: albedo * world
    assert tilted < 0.97 * flat
    np.testing.assert_array_equal(tilted_pass, flat_pass)


def test_a_corner_without_a_frame_keeps_the_surface_s_normal():
    """Zero tangent and bitangent (a mesh MikkTSpace could not frame): the map is left out
    there, as Cycles falls back to the unmapped normal, whatever its colour."""
    vertices, indices, uvs = quad()
    tilt = (math.sin(TILT), 0.0, -math.cos(TILT))  # even one pointing into the surface
    job = make_job(
        vertices,
        indices,
        SIZE,
        SIZE,
        albedo=(0.5, 0.5, 0.5),
        lights=sun(LIGHT),
        world_color=(0.0, 0.0, 0.0),
        samples=4,
        **normal_map_inputs(indices, uvs, encoded(tilt), tangents=np.zeros((3 * len(indices), 6), np.float32)),
    )
    assert float(render_image(job, SIZE, SIZE)[0][..., 0].mean()) == pytest.approx(render(LIGHT), rel=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"normal_map": {"texture": np.array([0], np.int32)}}, r"needs corner_tangents"),
        ({"normal_map": {"image": np.array([0], np.int32)}}, r"keys must be 'texture' or 'strength'"),
        ({"normal_map": {"strength": f32([1.0])}}, r"needs 'texture'"),
        ({"normal_map": np.array([0], np.int32)}, "must be a dict"),
        ({"normal_map": {"texture": np.array([2], np.int32)}}, r"normal_map\['texture'\]\[0\] must be -1 or an index"),
        (
            {"normal_map": {"texture": np.array([0], np.int32), "strength": f32([-1.0])}},
            r"strength'\]\[0\] must lie in \[0, 10\]",
        ),
        (
            {"normal_map": {"texture": np.array([0], np.int32)}, "corner_tangents": np.zeros((5, 6), np.float32)},
            "3 rows per triangle",
        ),
        (
            {
                "normal_map": {"texture": np.array([0], np.int32)},
                "corner_tangents": np.full((6, 6), np.nan, np.float32),
            },
            "finite tangent and bitangent",
        ),
    ],
)
def test_bad_normal_map_input_raises_value_error(kwargs, message):
    vertices, indices, uvs = quad()
    textures = [{"pixels": np.full((1, 1, 3), 0.5, np.float32)}]
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, textures=textures, corner_uvs=uvs, **kwargs)
