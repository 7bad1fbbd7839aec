"""Emissive triangles as light sources (native/src/render/emitters.h): a diffuse or rough
point draws one point on the emitters (a triangle by power, a point uniformly on it) and
traces one shadow ray to it; the rays it samples that hit an emitter add its light
weighted against that sample's (the balance heuristic), so every emitter's light is
counted once. Against Tandem's own area light of the same shape and radiance, against the
rays that find the emitter when it is not sampled (Cycles' Emission Sampling None), and
in the render plan; Cycles side by side is in tests/test_lights_cycles.py."""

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


def test_a_sampled_emitter_lights_a_diffuse_sheet_as_the_area_light_of_its_shape():
    """Both draw points uniformly on the same square (the emitter: one of its two
    triangles by power, then uniformly on it), so the images agree to their noise:
    measured 0.02 % on the mean."""
    light, _ = _with_area_light(samples=256)
    emitter, stats = _with_emitter(samples=256)
    assert stats["emitter_triangles"] == 2 and "shadow" in stats["ray_types"]
    assert light.mean() > 0.0
    assert emitter.mean() == pytest.approx(light.mean(), rel=2e-3)
    # Per pixel within their noise (soft light).
    assert np.abs(emitter - light).max() < 0.1 * light.max()


def test_a_sampled_emitter_lights_rough_metal_as_the_area_light_of_its_shape():
    """On rough metal the emitter's light comes by its shadow rays and by the reflections
    that hit it, weighted against each other (the balance heuristic); the area light's by
    shadow rays alone. The same light over seeds (measured 0.05 %, 0.4 standard errors)."""
    metal = {"metallic": f32([1.0]), "roughness": f32([0.5])}
    light = [_with_area_light(samples=256, seed=seed, **metal)[0].mean() for seed in range(4)]
    emitter = [_with_emitter(samples=256, seed=seed, **metal)[0].mean() for seed in range(4)]
    mean_l, error_l = mean_and_standard_error(light)
    mean_e, error_e = mean_and_standard_error(emitter)
    assert abs(mean_e - mean_l) < 4.5 * math.hypot(error_l, error_e) + 1e-4 * mean_l


def test_an_emitter_is_counted_once_whether_sampled_or_hit():
    """With one GI bounce, a sampled emitter lights the sheet by its shadow rays and the
    bounces that hit it, weighted against each other; an unsampled one by the bounces only:
    the same light, the first far less noisy. Compared over seeds within 4.5 standard errors."""
    sampled, unsampled = [], []
    for seed in range(6):
        sampled.append(_with_emitter(size=8, samples=256, seed=seed, gi_bounces=1)[0].mean())
        unsampled.append(_with_emitter(size=8, samples=256, seed=seed, gi_bounces=1, sampled=False)[0].mean())
    mean_s, error_s = mean_and_standard_error(sampled)
    mean_u, error_u = mean_and_standard_error(unsampled)
    assert abs(mean_s - mean_u) < 4.5 * math.hypot(error_s, error_u) + 1e-4 * mean_u
    assert error_s < 0.2 * error_u  # the shadow rays find the small emitter, the bounces seldom do


def _render_quads(quads, base_colors, emission, sampled, size, camera_z, **options):
    """Quads, each of a material of its own (a base colour, an emission), seen looking down
    from camera_z, with no lights in a black world; the emitters sampled as lights or not."""
    vertices, indices = merge(quads)
    job = make_job(
        vertices,
        indices,
        size,
        size,
        camera=ortho_down_camera(center=(0.0, 0.0, camera_z), half_size=1.0),
        lights=[],
        base_colors=base_colors,
        triangle_material=np.repeat(np.arange(len(quads), dtype=np.uint32), 2),
        emission=f32(emission),
        emission_sampling=[sampled] * len(quads),
        world_color=(0.0, 0.0, 0.0),
        **{"samples": 64, **options},
    )
    return render_image(job, size, size)[0][..., :3]


def _under_a_large_emitter(roughness, sampled, transmission=0.0, ior=1.5):
    """A sheet (metal, or glass) under a 12 x 12 emitter, seen from between them (the
    camera looks down from below the emitter, which it does not see)."""
    return _render_quads(
        [_quad(0.0, 3.0, 0.0), _quad(4.0, 6.0, 0.0)],
        [(0.9, 0.9, 0.9), (0.0, 0.0, 0.0)],
        [(0.0, 0.0, 0.0), (1.0, 1.0, 1.0)],
        sampled,
        16,
        3.0,
        metallic=f32([0.0 if transmission else 1.0, 0.0]),
        transmission=f32([transmission, 0.0]),
        ior=f32([ior, 1.45]),
        roughness=f32([roughness, 0.0]),
    )


@pytest.mark.parametrize("roughness", [0.05, 0.2, 0.4])
def test_a_narrow_lobe_under_a_large_emitter_is_weighted_toward_its_own_rays(roughness):
    """Shadow rays to a uniformly drawn point of a large emitter seldom fall in a narrow
    lobe; the lobe's own reflections find it at once. Weighted against each other (the
    balance heuristic), the sampled emitter shows what the unsampled one does, with little
    noise (without the weights, roughness 0.05 came out at 3 % of the light, per-pixel
    noise 5x the mean). Measured: means within 0.1 %, noise 0.8-2.9 % per pixel."""
    sampled, unsampled = _under_a_large_emitter(roughness, True), _under_a_large_emitter(roughness, False)
    assert sampled.mean() == pytest.approx(unsampled.mean(), rel=3e-3)
    assert sampled.std() < 0.05 * sampled.mean()


@pytest.mark.parametrize("ior", [1.0, 1.00005, 1.01])
def test_rough_glass_of_ior_near_1_shows_the_emitter_behind_it(ior):
    """Below 1e-4 from IOR 1 rough glass refracts straight on (a delta, which light
    sampling cannot see): that ray sees the emitter as an ideal refraction does."""
    images = [
        _render_quads(
            [_quad(0.0, 3.0, 0.0), _quad(-2.0, 6.0, 0.0)],
            [(1.0, 1.0, 1.0), (0.0, 0.0, 0.0)],
            [(0.0, 0.0, 0.0), (2.0, 2.0, 2.0)],
            sampled,
            8,
            3.0,
            transmission=f32([1.0, 0.0]),
            ior=f32([ior, 1.45]),
            roughness=f32([0.5, 0.0]),
            max_depth=2,
        )
        for sampled in (True, False)
    ]
    assert images[0].mean() > 1.9
    assert images[0].mean() == pytest.approx(images[1].mean(), rel=2e-3)


def test_bent_shading_normals_keep_the_sampled_emitter_s_light():
    """Shading normals tilted 40 degrees from the sheet's: a GI direction drawn below the
    surface is mirrored back above it, so the bounce's density is not cos / pi there. The
    emitter sample weighs the diffuse part by the bounce's own density, so sampled and
    unsampled emitters still give the same light (before, 2.5 % darker at 30 degrees)."""
    quads = [_quad(0.0, 3.0, 0.0), _quad(4.0, 6.0, 0.0), _quad(0.5, 1.0, 2.5)]
    normals = np.tile(f32([0.0, 0.0, 1.0]), (18, 1))
    normals[:6] = (math.sin(math.radians(40.0)), 0.0, math.cos(math.radians(40.0)))

    def render(sampled, seed):
        base_colors = [(0.9, 0.8, 0.7), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
        emission = [(0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (3.0, 2.0, 1.0)]
        image = _render_quads(
            quads, base_colors, emission, sampled, 16, 2.0, corner_normals=normals, seed=seed, gi_bounces=1
        )
        return image.mean()

    sampled, unsampled = [render(True, k) for k in range(6)], [render(False, k) for k in range(6)]
    mean_s, error_s = mean_and_standard_error(sampled)
    mean_u, error_u = mean_and_standard_error(unsampled)
    assert abs(mean_s - mean_u) < 4.5 * math.hypot(error_s, error_u) + 1e-4 * mean_u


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


def test_no_emitter_light_comes_through_a_sheet_with_bent_normals():
    """An open sheet whose shading normals lean 60 degrees from its facets, between an
    emitter beside it above and one below it, with one GI bounce. A quarter of the bounces
    drawn about the bent normals fall below the sheet: they end there, as in Cycles, and
    the emitter samples there light nothing either, so none of the light below (blue) gets
    through, sampled or found by bounces; the light above (red) is the same both ways."""
    sheet_v, sheet_i = _quad(0.0, 2.0, 0.0)
    above_v, above_i = _quad(1.0, 1.0, 4.0)  # beside the view, which the sheet fills
    below_v, below_i = _quad(-1.0, 5.0, 0.0)
    vertices, indices = merge([(sheet_v, sheet_i), (above_v, above_i[:, ::-1]), (below_v, below_i)])
    tilt = math.radians(60.0)
    normals = np.tile(f32([(math.sin(tilt), 0.0, math.cos(tilt))]), (3 * len(indices), 1))
    red = []
    for sampled in (True, False):
        job = make_job(
            vertices,
            indices,
            16,
            16,
            camera=ortho_down_camera(half_size=1.0),
            lights=[],
            base_colors=[(0.8, 0.8, 0.8), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)],
            triangle_material=np.repeat(np.arange(3, dtype=np.uint32), 2),
            emission=f32([(0.0, 0.0, 0.0), (4.0, 0.0, 0.0), (0.0, 0.0, 1.0)]),
            emission_sampling=[sampled] * 3,
            corner_normals=normals,
            world_color=(0.0, 0.0, 0.0),
            gi_bounces=1,
            samples=256,
        )
        rgb = render_image(job, 16, 16)[0][..., :3]
        assert not rgb[..., 2].any(), sampled
        red.append(rgb[..., 0].mean())
    assert red[1] > 0.0 and abs(red[0] / red[1] - 1.0) < 0.03, red
