"""Emissive triangles as light sources (native/src/render/emitters.h): a diffuse or rough
point draws one point on the emitters (a triangle by power, a point uniformly on it) and
traces one shadow ray to it; the rays it samples then add nothing when they hit an
emitter, so every emitter's light is counted once. Against Tandem's own area light of the
same shape and radiance, against the rays that find the emitter when it is not sampled
(Cycles' Emission Sampling None), and in the render plan; Cycles side by side is in
tests/test_lights_cycles.py."""

import math

import numpy as np
import pytest
from meshes import grid, merge
from render_inputs import make_job, mean_and_standard_error, ortho_down_camera, render_image

RADIANCE, HALF, HEIGHT, CENTRE_X = 2.0, 0.75, 1.5, 2.6  # the emitter: beside the view, above the sheet


def f32(values):
    return np.array(values, np.float32)


def _quad(z, half, cx):
    vertices = f32([(cx - half, -half, z), (cx + half, -half, z), (cx + half, half, z), (cx - half, half, z)])
    return vertices, np.array([(0, 1, 2), (0, 2, 3)], np.uint32)


SHEET = grid(8, size=4.0)
COMMON = {"camera": ortho_down_camera(half_size=1.5), "world_color": (0.0, 0.0, 0.0)}


def _with_area_light(size=16, samples=64, seed=0, **material):
    """The sheet lit by an area light where the emitter would be, facing down."""
    lights = {
        "type": ["area"],
        "position": f32([(CENTRE_X, 0.0, HEIGHT)]),
        "color": f32([(RADIANCE,) * 3]),
        "direction": f32([(0.0, 0.0, -1.0)]),
        "axis_u": f32([(1.0, 0.0, 0.0)]),
        "size": f32([(2 * HALF, 2 * HALF)]),
    }
    job = make_job(
        *SHEET, size, size, lights=lights, albedo=(1.0, 1.0, 1.0), samples=samples, seed=seed, **material, **COMMON
    )
    return render_image(job, size, size)[0][..., :3], job.stats()


def _with_emitter(size=16, samples=64, seed=0, sampled=True, **options):
    """The sheet (material 0) and an emissive quad (material 1: black, emitting RADIANCE)."""
    emitter = _quad(HEIGHT, HALF, CENTRE_X)
    vertices, indices = merge([SHEET, emitter])
    material = {key: options.pop(key) for key in ("metallic", "roughness") if key in options}
    material = {key: np.concatenate([value, f32([0.0])]) for key, value in material.items()}
    job = make_job(
        vertices,
        indices,
        size,
        size,
        lights=[],
        base_colors=[(1.0, 1.0, 1.0), (0.0, 0.0, 0.0)],
        triangle_material=np.repeat(np.array([0, 1], np.uint32), [len(SHEET[1]), len(emitter[1])]),
        emission=f32([(0.0, 0.0, 0.0), (RADIANCE,) * 3]),
        emission_sampling=[sampled, sampled],
        samples=samples,
        seed=seed,
        **material,
        **options,
        **COMMON,
    )
    return render_image(job, size, size)[0][..., :3], job.stats()


@pytest.mark.parametrize("material", [{}, {"metallic": f32([1.0]), "roughness": f32([0.5])}], ids=["diffuse", "metal"])
def test_a_sampled_emitter_lights_as_the_area_light_of_its_shape(material):
    """Both draw points uniformly on the same square (the emitter: one of its two
    triangles by power, then uniformly on it), so the images agree to their noise:
    measured 0.02 % on the mean (diffuse) and 0.13 % (rough metal, two standard errors)."""
    light, _ = _with_area_light(samples=256, **material)
    emitter, stats = _with_emitter(samples=256, **material)
    assert stats["emitter_triangles"] == 2 and "shadow" in stats["ray_types"]
    assert light.mean() > 0.0
    assert emitter.mean() == pytest.approx(light.mean(), rel=2e-3)
    # Per pixel within their noise (64 samples, soft light).
    assert np.abs(emitter - light).max() < 0.1 * light.max()


def test_an_emitter_is_counted_once_whether_sampled_or_hit():
    """With one GI bounce, a sampled emitter is lit by its shadow rays only (the bounces
    that hit it add nothing), an unsampled one by the bounces only: the same light, the
    first far less noisy. Compared over seeds within 4.5 standard errors."""
    sampled, unsampled = [], []
    for seed in range(6):
        sampled.append(_with_emitter(size=8, samples=256, seed=seed, gi_bounces=1)[0].mean())
        unsampled.append(_with_emitter(size=8, samples=256, seed=seed, gi_bounces=1, sampled=False)[0].mean())
    mean_s, error_s = mean_and_standard_error(sampled)
    mean_u, error_u = mean_and_standard_error(unsampled)
    assert abs(mean_s - mean_u) < 4.5 * math.hypot(error_s, error_u) + 1e-4 * mean_u
    assert error_s < 0.2 * error_u  # the shadow rays find the small emitter, the bounces seldom do


def test_the_plan_samples_emitters_only_where_they_light_something():
    _, stats = _with_emitter(size=8, samples=1)
    assert not [reason for reason in stats["left_out"] if reason.startswith(("emitter", "shadow rays"))]
    _, stats = _with_emitter(size=8, samples=1, sampled=False)
    assert stats["emitter_triangles"] == 0
    assert "emitter sampling: no emissive surface sampled as a light" in stats["left_out"]
    assert "shadow rays: the scene has no lights and no emissive surface" in stats["left_out"]
    # Nothing diffuse or rough to light: a mirror sheet.
    _, stats = _with_emitter(size=8, samples=1, metallic=f32([1.0]), roughness=f32([0.0]))
    assert stats["emitter_triangles"] == 0
    assert "emitter sampling: no diffuse or rough surface to light" in stats["left_out"]


def test_emitters_render_the_same_for_any_strategy_thread_count_and_tile_size():
    reference, _ = _with_emitter(size=24, samples=2, gi_bounces=1, strategy="bvh")
    for options in ({"strategy": "bsp"}, {"strategy": "coupled", "threads": 2, "tile_size": 8}):
        image, _ = _with_emitter(size=24, samples=2, gi_bounces=1, **options)
        assert np.array_equal(image, reference), options


def test_emission_sampling_must_be_booleans():
    with pytest.raises(ValueError, match="emission_sampling"):
        make_job(*SHEET, 8, 8, emission_sampling=np.array([0.5], np.float32))
