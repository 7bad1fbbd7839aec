"""The native tile renderer: physically right direct light, complete and deterministic
tiles, prompt cancellation, clear errors."""

import math
import threading
import time

import numpy as np
import pytest
from meshes import sphere
from render_inputs import make_job, ortho_down_camera, plane_scene, render_image

W = H = 64


def pixel_centers(width, height, half_size=2.0):
    xs = (np.arange(width) + 0.5) / width * 2 * half_size - half_size
    ys = (np.arange(height) + 0.5) / height * 2 * half_size - half_size
    return np.meshgrid(xs, ys, indexing="xy")


def test_point_light_on_lambert_plane_matches_the_formula():
    vertices, indices = plane_scene()
    intensity, height, albedo = 10.0, 2.0, 0.5
    job = make_job(
        vertices, indices, W, H, lights=[((0, 0, height), (intensity,) * 3)], albedo=(albedo,) * 3, samples=64
    )
    image, _ = render_image(job, W, H)
    # The exact pixel average of rho/pi * I * cos / d^2 (cos = h/d), by 16x16 supersampling.
    sub = 16
    x, y = pixel_centers(W * sub, H * sub)
    d2 = x**2 + y**2 + height**2
    radiance = albedo / math.pi * intensity * (height / np.sqrt(d2)) / d2
    expected = radiance.reshape(H, sub, W, sub).mean(axis=(1, 3))
    # 64 low-discrepancy samples leave < 0.3 % error where the radiance varies most.
    assert np.allclose(image[..., 0], expected, rtol=3e-3)
    assert np.allclose(image[..., 0], image[..., 2])
    assert np.allclose(image[..., 3], 1.0)


def test_blocker_casts_a_shadow_and_background_shows_world_color():
    vertices, indices = plane_scene(with_blocker=True)
    camera = ortho_down_camera(half_size=8.0)  # sees past the 10 x 10 plane
    job = make_job(vertices, indices, W, H, camera=camera, lights=[((0, 0, 3.0), (10.0,) * 3)])
    image, _ = render_image(job, W, H)
    x, y = pixel_centers(W, H, 8.0)
    # Directly under the blocker's shadow (the blocker itself is seen from above, lit
    # from above): look at the rim around it that is on the plane but in shadow.
    on_plane = (np.abs(x) < 5) & (np.abs(y) < 5)
    background = ~((np.abs(x) < 5.1) & (np.abs(y) < 5.1))
    assert np.allclose(image[background][:, :3], [0.1, 0.2, 0.3])
    # The blocker (|x|, |y| < 0.5, z in [1, 1.2]) under a light at z = 3 shadows the plane
    # out to 0.5 * 3 / (3 - 1.2) = 0.83 (a square): the band seen beside the blocker is dark.
    square = np.maximum(np.abs(x), np.abs(y))
    ring = on_plane & (square > 0.55) & (square < 0.8)
    lit = on_plane & (square > 1.0) & (square < 2.0)
    assert ring.any() and lit.any()
    assert image[ring][:, 0].max() == 0.0
    assert image[lit][:, 0].min() > 0.0


def test_transparent_background_has_zero_alpha():
    vertices, indices = plane_scene()
    job = make_job(vertices, indices, W, H, camera=ortho_down_camera(half_size=8.0), transparent_background=True)
    image, _ = render_image(job, W, H)
    x, y = pixel_centers(W, H, 8.0)
    outside = ~((np.abs(x) < 5.1) & (np.abs(y) < 5.1))
    inside = (np.abs(x) < 4.9) & (np.abs(y) < 4.9)
    assert np.all(image[outside][:, 3] == 0.0) and np.all(image[inside][:, 3] == 1.0)


def test_tiles_cover_the_image_exactly_once():
    vertices, indices = plane_scene()
    job = make_job(vertices, indices, 100, 70, tile_size=32)
    _, coverage = render_image(job, 100, 70)
    assert np.all(coverage == 1)
    stats = job.stats()
    assert stats["tiles_done"] == stats["tiles_total"] == 4 * 3
    assert stats["primary_rays"] == 100 * 70
    assert stats["finished"] and not stats["cancelled"]


def test_image_is_identical_for_any_thread_count_and_tile_size():
    vertices, indices = sphere(radius=1.5)
    images = []
    for threads, tile in ((1, 16), (2, 64), (0, 7)):
        camera = ortho_down_camera(half_size=2.0)
        job = make_job(
            vertices,
            indices,
            W,
            H,
            camera=camera,
            samples=4,
            seed=3,
            threads=threads,
            tile_size=tile,
            lights=[((1.0, 1.0, 4.0), (20.0,) * 3)],
        )
        images.append(render_image(job, W, H)[0])
    assert np.array_equal(images[0], images[1]) and np.array_equal(images[0], images[2])


def test_estimated_error_falls_with_samples_and_tracks_the_true_error():
    vertices, indices = sphere(radius=1.5)
    lights = [((1.0, 1.0, 4.0), (20.0,) * 3)]
    reference = render_image(make_job(vertices, indices, W, H, samples=1024, lights=lights), W, H)[0]
    estimates, true_errors = [], []
    for samples in (4, 64):
        job = make_job(vertices, indices, W, H, samples=samples, seed=11, lights=lights)
        image = render_image(job, W, H)[0]
        estimates.append(job.stats()["estimated_error"])
        rgb, ref = image[..., :3], reference[..., :3]
        true_errors.append(float(np.sqrt(np.sum((rgb - ref) ** 2) / np.sum(ref**2))))
    assert estimates[1] < estimates[0] / 2, f"estimates {estimates}"
    for estimate, true in zip(estimates, true_errors, strict=True):
        assert true / 4 < estimate < true * 4, f"estimate {estimate} vs true {true}"
    single = make_job(vertices, indices, 8, 8, samples=1)
    render_image(single, 8, 8)
    assert single.stats()["estimated_error"] is None


def test_seed_changes_the_sample_pattern():
    vertices, indices = sphere(radius=1.5)
    a = render_image(make_job(vertices, indices, W, H, seed=1, lights=[((1, 1, 4), (20.0,) * 3)]), W, H)[0]
    b = render_image(make_job(vertices, indices, W, H, seed=2, lights=[((1, 1, 4), (20.0,) * 3)]), W, H)[0]
    assert not np.array_equal(a, b)


@pytest.mark.timing
def test_cancel_stops_the_render_within_100_ms():
    vertices, indices = sphere(rings=256, segments=512)  # 260K triangles
    job = make_job(vertices, indices, 1024, 1024, samples=256, camera=ortho_down_camera(half_size=2.5))
    job.start()
    # Cancel once tracing runs (the tree build itself is not interruptible).
    deadline = time.perf_counter() + 30
    while job.stats()["build_seconds"] == 0 and time.perf_counter() < deadline:
        time.sleep(0.01)
    time.sleep(0.1)
    t0 = time.perf_counter()
    job.cancel()
    job.join()
    elapsed = time.perf_counter() - t0
    stats = job.stats()
    # Cut short: fewer samples than asked for. (A cancel between two passes leaves every
    # tile at the last pass's count, so tiles_done may equal tiles_total.)
    assert stats["cancelled"] and stats["samples_done"] < 256
    assert elapsed < 0.1, f"cancellation took {elapsed * 1000:.0f} ms"


@pytest.mark.timing
def test_cancel_during_the_tree_build_is_prompt_too():
    vertices, indices = sphere(rings=512, segments=1024)  # 1M triangles: a build of a second or more
    job = make_job(vertices, indices, 256, 256, samples=4)
    job.start()
    time.sleep(0.05)
    t0 = time.perf_counter()
    job.cancel()
    job.join()
    elapsed = time.perf_counter() - t0
    stats = job.stats()
    assert stats["cancelled"] and stats["tiles_done"] == 0 and not stats["error"]
    assert elapsed < 0.1, f"cancelling the build took {elapsed * 1000:.0f} ms"
    # Nothing is left broken: a new job over the same mesh builds and renders normally.
    again = make_job(vertices, indices, 16, 16)
    assert render_image(again, 16, 16)[1].min() == 1


def test_wait_tiles_does_not_hold_the_gil():
    vertices, indices = sphere()
    job = make_job(vertices, indices, 256, 256, samples=64)
    job.start()
    ticks = []
    ticker = threading.Thread(
        target=lambda: [ticks.append(time.perf_counter()) or time.sleep(0.005) for _ in range(20)]
    )
    ticker.start()
    job.wait_tiles(0.2)
    ticker.join()
    job.cancel()
    job.join()
    assert len(ticks) == 20


def test_dropping_a_running_job_cancels_it():
    vertices, indices = sphere()
    job = make_job(vertices, indices, 512, 512, samples=512)
    job.start()
    t0 = time.perf_counter()
    del job  # the destructor cancels and joins
    assert time.perf_counter() - t0 < 0.5


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"width": 0}, "image size"),
        ({"samples": 0}, "samples"),
        ({"triangle_material": np.zeros(3, np.uint32)}, "one entry per triangle"),
        ({"base_colors": np.zeros((0, 3), np.float32)}, "at least one material"),
        (
            {
                "lights": {
                    "type": ["point"],
                    "position": np.zeros((1, 3)),
                    "color": np.ones((1, 3)),
                    "cast_shadow": np.ones(2, bool),
                }
            },
            "cast_shadow",
        ),
        ({"world_color": [np.nan, 0, 0]}, "world_color"),
        # Flags are booleans or 0/1: 0.5 or 256 would convert to False without a word.
        ({"multiscatter": np.array([0.5], np.float32)}, "multiscatter must hold booleans"),
        ({"multiscatter": np.array([256])}, r"multiscatter\[0\] must be 0 or 1"),
        ({"multiscatter": np.array([True, False])}, "multiscatter must have shape"),
        ({"specular_ior_level": np.array([-0.1], np.float32)}, r"specular_ior_level\[0\] must be finite and >= 0"),
        ({"specular_ior_level": np.array([np.inf], np.float32)}, r"specular_ior_level\[0\] must be finite"),
        ({"specular_ior_level": np.array([0.5, 0.5], np.float32)}, "specular_ior_level"),
        ({"specular_tint": np.ones((2, 3), np.float32)}, "specular_tint must have one row per material"),
        ({"specular_tint": np.array([[1.0, -1.0, 0.0]], np.float32)}, "specular_tint row 0 must be finite and >= 0"),
        ({"specular_tint": np.array([[1.0, np.nan, 0.0]], np.float32)}, "specular_tint row 0"),
    ],
)
def test_bad_render_input_raises_value_error(override, message):
    vertices, indices = plane_scene()
    with pytest.raises(ValueError, match=message):
        _make_with(vertices, indices, **override)


def _make_with(vertices, indices, **overrides):
    import tandem_core

    args = {
        "width": 8,
        "height": 8,
        "camera": ortho_down_camera(),
        "base_colors": np.array([[0.5, 0.5, 0.5]], np.float32),
        "triangle_material": np.zeros(len(indices), np.uint32),
        "lights": {"type": ["point"], "position": np.zeros((1, 3), np.float32), "color": np.ones((1, 3), np.float32)},
        "world_color": np.zeros(3, np.float32),
    }
    args.update(overrides)
    return tandem_core.RenderJob(tandem_core.Scene(vertices, indices), **args)


def test_bad_camera_raises_value_error():
    vertices, indices = plane_scene()
    camera = ortho_down_camera()
    camera["window"] = np.array([1, -1, -1, 1], np.float32)
    with pytest.raises(ValueError, match="window"):
        make_job(vertices, indices, 8, 8, camera=camera)
    del camera["up"]
    with pytest.raises(ValueError, match="missing 'up'"):
        make_job(vertices, indices, 8, 8, camera=camera)


def _noisy_job(**kwargs):
    """A sphere over a plane lit by AO only: every sample is noisy."""
    from meshes import grid

    from tools.scenes import merge

    vertices, indices = merge([grid(8, size=5.0), sphere(center=(0, 0, 1.0), radius=1.0, rings=16, segments=32)])
    return make_job(vertices, indices, 48, 48, lights=[], ao_samples=1, ao_distance=3.0, **kwargs)


def test_passes_double_the_samples_and_record_error_against_time():
    job = _noisy_job(samples=16)
    _, coverage = render_image(job, 48, 48)
    stats = job.stats()
    passes = stats["passes"]
    assert [p["samples"] for p in passes] == [2, 4, 8, 16]
    assert np.all(coverage == 4), "every pass streams every tile once"
    seconds = [p["seconds"] for p in passes]
    errors = [p["estimated_error"] for p in passes]
    assert seconds == sorted(seconds) and seconds[-1] <= stats["render_seconds"]
    # Monte Carlo error falls as 1 / sqrt(samples): about 2.8x from 2 to 16 samples.
    assert errors[-1] < errors[0] / 2 and stats["estimated_error"] == errors[-1]
    assert stats["stop_reason"] == "samples" and stats["samples_done"] == 16 and stats["progress"] == 1.0


def test_noise_threshold_stops_when_the_estimate_is_below_it():
    job = _noisy_job(samples=1 << 16, noise_threshold=0.05)
    image, _ = render_image(job, 48, 48)
    stats = job.stats()
    assert stats["stop_reason"] == "noise threshold"
    assert stats["estimated_error"] <= 0.05 < stats["passes"][-2]["estimated_error"]
    assert stats["samples_done"] < 1 << 16 and np.isfinite(image).all()


@pytest.mark.timing
def test_time_limit_stops_the_render_with_every_tile_delivered():
    job = _noisy_job(samples=1 << 20, time_limit=0.4, tile_size=16)
    t0 = time.perf_counter()
    image, coverage = render_image(job, 48, 48)
    elapsed = time.perf_counter() - t0
    stats = job.stats()
    assert stats["stop_reason"] == "time limit" and not stats["cancelled"]
    assert 0.4 <= stats["render_seconds"] < 0.6 and elapsed < 2.0
    assert coverage.min() >= 1 and np.isfinite(image).all() and image[..., 3].min() == 1.0


@pytest.mark.parametrize(("option", "value"), [("time_limit", -1.0), ("noise_threshold", float("nan"))])
def test_bad_stopping_rules_raise_value_error(option, value):
    vertices, indices = plane_scene()
    with pytest.raises(ValueError, match=option):
        make_job(vertices, indices, 8, 8, **{option: value})


# --- Light types (point with radius, spot, sun, area) against closed forms -------------

ALBEDO = 0.5


def _centre_radiance(lights, samples=256, half_size=0.02, **kwargs):
    """Mean red radiance of a tiny patch at the plane's centre (so every pixel sees the same
    point), lit by `lights` (RenderJob's lights dict), with a black world."""
    vertices, indices = plane_scene()
    job = make_job(
        vertices,
        indices,
        8,
        8,
        camera=ortho_down_camera(half_size=half_size),
        lights=lights,
        albedo=(ALBEDO,) * 3,
        world_color=(0.0, 0.0, 0.0),
        samples=samples,
        **kwargs,
    )
    image, _ = render_image(job, 8, 8)
    return float(image[..., 0].mean()), image


def _light(kind, **fields):
    arrays = {"type": [kind], "position": np.array([fields.pop("position", (0.0, 0.0, 2.0))], np.float32)}
    arrays["color"] = np.array([fields.pop("color", (10.0, 10.0, 10.0))], np.float32)
    for key, value in fields.items():
        arrays[key] = np.array([value], np.float32 if not isinstance(value, bool) else bool)
    return arrays


@pytest.mark.parametrize("sphere", [False, True])
def test_point_light_with_radius_matches_its_closed_form(sphere):
    intensity, height, radius = 10.0, 2.0, 0.8
    value, _ = _centre_radiance(_light("point", color=(intensity,) * 3, radius=radius, sphere=sphere))
    # Radiance I / (pi r^2) over the solid angle it subtends: a sphere straight above lights
    # a facing plane exactly as a point does (sin^2 = r^2 / d^2); a disk facing the point
    # has sin^2 = r^2 / (r^2 + d^2).
    sin2 = radius**2 / (height**2 if sphere else height**2 + radius**2)
    expected = ALBEDO * intensity / (math.pi * radius**2) * sin2
    assert value == pytest.approx(expected, rel=0.01)


def test_radius_zero_point_light_and_angle_zero_sun_are_exact():
    point, _ = _centre_radiance(_light("point", radius=0.0), samples=1)
    assert point == pytest.approx(ALBEDO / math.pi * 10.0 / 4.0, rel=3e-4)  # the patch spans 0.04
    # A sun of 3 W/m^2 from 60 degrees off the normal: albedo / pi * E * cos.
    direction = (-math.sin(math.pi / 3), 0.0, -math.cos(math.pi / 3))
    sun, _ = _centre_radiance(_light("sun", color=(3.0,) * 3, direction=direction), samples=1)
    assert sun == pytest.approx(ALBEDO / math.pi * 3.0 * 0.5, rel=1e-6)


def test_sun_with_an_angle_keeps_its_irradiance():
    # Radiance E / (pi sin^2 a) over a cone of half-angle a around the normal: exactly E.
    value, _ = _centre_radiance(_light("sun", color=(3.0,) * 3, direction=(0.0, 0.0, -1.0), angle=math.radians(40)))
    assert value == pytest.approx(ALBEDO / math.pi * 3.0, rel=0.01)


@pytest.mark.parametrize("ellipse", [False, True])
def test_area_light_matches_the_form_factor(ellipse):
    radiance, height, side = 2.0, 1.0, 1.5
    value, _ = _centre_radiance(
        _light(
            "area",
            position=(0.0, 0.0, height),
            color=(radiance,) * 3,
            direction=(0.0, 0.0, -1.0),
            size=(side, side),
            ellipse=ellipse,
        ),
        samples=512,
    )
    if ellipse:  # a disk of radius R straight above: E = pi L R^2 / (R^2 + h^2)
        irradiance = math.pi * radiance * (side / 2) ** 2 / ((side / 2) ** 2 + height**2)
    else:  # four corner rectangles of (side/2)^2, each with the classic corner form factor
        x = y = side / 2 / height
        corner = (
            x / math.sqrt(1 + x**2) * math.atan(y / math.sqrt(1 + x**2))
            + y / math.sqrt(1 + y**2) * math.atan(x / math.sqrt(1 + y**2))
        ) / (2 * math.pi)
        irradiance = math.pi * radiance * 4 * corner
    assert value == pytest.approx(ALBEDO / math.pi * irradiance, rel=0.01)
    # One-sided: turned away from the plane it lights nothing.
    away, _ = _centre_radiance(_light("area", color=(radiance,) * 3, direction=(0.0, 0.0, 1.0), size=(side, side)))
    assert away == 0.0


def test_spot_cone_masks_a_point_light_without_concentrating_it():
    point, _ = _centre_radiance(_light("point"), samples=1)
    # Straight below a spot pointing down: the full intensity, as from a point light.
    spot = _light("spot", direction=(0.0, 0.0, -1.0), spot_size=math.radians(60), spot_blend=0.5)
    assert _centre_radiance(spot, samples=1)[0] == pytest.approx(point, rel=1e-6)
    # Tilted so that the plane's centre is 27 degrees off the axis (inside the 30 degree
    # half-angle, in the blend): Cycles' smoothstep((cos - cos_half) / ((1 - cos_half) blend)).
    tilt = math.radians(27)
    spot["direction"] = np.array([[math.sin(tilt), 0.0, -math.cos(tilt)]], np.float32)
    f = (math.cos(tilt) - math.cos(math.radians(30))) / ((1 - math.cos(math.radians(30))) * 0.5)
    f = min(max(f, 0.0), 1.0)
    blended = _centre_radiance(spot, samples=1, half_size=1e-4)[0]
    assert blended == pytest.approx(point * f * f * (3 - 2 * f), rel=1e-3)
    spot["direction"] = np.array([[1.0, 0.0, -0.2]], np.float32)  # far outside the cone
    assert _centre_radiance(spot, samples=1)[0] == 0.0


def test_soft_lights_give_the_same_image_for_any_threads_tiles_and_strategy():
    vertices, indices = plane_scene(with_blocker=True)
    lights = {
        "type": ["point", "area", "sun", "spot"],
        "position": np.array([[0.5, 0.2, 3.0], [-1.0, 0.0, 2.5], [0, 0, 0], [1.0, 1.0, 3.0]], np.float32),
        "color": np.array([[10, 9, 8], [3, 3, 4], [1, 1, 1], [20, 20, 20]], np.float32),
        "direction": np.array([[0, 0, -1], [0.3, 0, -1], [0.2, 0.1, -1], [-0.3, -0.3, -1]], np.float32),
        "radius": np.array([0.3, 0, 0, 0.2], np.float32),
        "angle": np.array([0, 0, 0.2, 0], np.float32),
        "size": np.array([[1, 1], [1.0, 0.5], [1, 1], [1, 1]], np.float32),
    }
    images = []
    for threads, tile, strategy in ((1, 32, "coupled"), (2, 16, "coupled"), (2, 24, "bvh"), (1, 8, "bsp")):
        job = make_job(
            vertices, indices, 32, 32, lights=lights, samples=4, threads=threads, tile_size=tile, strategy=strategy
        )
        images.append(render_image(job, 32, 32)[0])
    assert images[0][..., :3].max() > 0.0
    for image in images[1:]:
        assert np.array_equal(image, images[0])


def test_soft_shadows_converge_over_samples():
    """The penumbra of an area light: a sample gives each point all or nothing of each
    shadow ray, many samples give the partial shadow."""
    vertices, indices = plane_scene(with_blocker=True)
    lights = _light("area", position=(0.0, 0.0, 3.0), color=(5.0,) * 3, direction=(0, 0, -1), size=(1.0, 1.0))
    one = render_image(make_job(vertices, indices, 32, 32, lights=lights, samples=1, world_color=(0, 0, 0)), 32, 32)[0]
    many = render_image(make_job(vertices, indices, 32, 32, lights=lights, samples=256, world_color=(0, 0, 0)), 32, 32)[
        0
    ]
    assert np.isfinite(many).all()
    # Same mean (unbiased), far less pixel noise.
    assert one[..., 0].mean() == pytest.approx(many[..., 0].mean(), rel=0.1)
    rough = np.abs(np.diff(one[..., 0], axis=1)).mean()
    smooth = np.abs(np.diff(many[..., 0], axis=1)).mean()
    assert smooth < rough


@pytest.mark.parametrize(
    ("lights", "message"),
    [
        ({"type": ["point"], "position": np.zeros((1, 3))}, "missing 'color'"),
        ({"type": ["lamp"], "position": np.zeros((1, 3)), "color": np.ones((1, 3))}, "'point', 'spot'"),
        ({"type": ["point"], "position": np.zeros((1, 3)), "color": np.ones((1, 3)), "colour": 1}, "unknown key"),
        ({"type": ["point"], "position": np.zeros((2, 3)), "color": np.ones((1, 3))}, "position"),
        ({"type": ["point"], "position": np.zeros((1, 3)), "color": -np.ones((1, 3))}, "color"),
        ({"type": ["point"], "position": np.zeros((1, 3)), "color": np.ones((1, 3)), "radius": [-1.0]}, "radius"),
        ({"type": ["spot"], "position": np.zeros((1, 3)), "color": np.ones((1, 3)), "spot_size": [0.0]}, "spot_size"),
        ({"type": ["sun"], "position": np.zeros((1, 3)), "color": np.ones((1, 3)), "angle": [4.0]}, "angle"),
        (
            {"type": ["sun"], "position": np.zeros((1, 3)), "color": np.ones((1, 3)), "direction": np.zeros((1, 3))},
            "direction",
        ),
        ({"type": ["area"], "position": np.zeros((1, 3)), "color": np.ones((1, 3)), "axis_u": [[0, 0, 1.0]]}, "axis_u"),
        ({"type": ["area"], "position": np.zeros((1, 3)), "color": np.ones((1, 3)), "size": [[1.0, np.nan]]}, "size"),
        ([1, 2, 3], "dict"),
    ],
)
def test_bad_lights_raise_value_error_naming_the_key(lights, message):
    vertices, indices = plane_scene()
    with pytest.raises(ValueError, match=message):
        _make_with(vertices, indices, lights=lights)
