"""The native renderer's passes besides Combined (depth, normal, AO) against closed forms,
computed only when asked for, and border regions that match the whole render exactly."""

import math

import numpy as np
import pytest
from meshes import box, grid, merge
from render_inputs import make_job, ortho_down_camera, plane_scene, render_image, render_with_passes
from test_coupled import render_showcase

import tandem_core

W = H = 32
AO_PASS_RAYS = 2  # kAoPassRays in native/src/render/settings.h
BACKGROUND_DEPTH = 1e10


def camera(position, right, up, back, window, orthographic=False):
    return {
        "position": np.array(position, np.float32),
        "right": np.array(right, np.float32),
        "up": np.array(up, np.float32),
        "back": np.array(back, np.float32),
        "window": np.array(window, np.float32),
        "orthographic": orthographic,
        "clip_start": 0.01,
        "clip_end": 1000.0,
    }


def window_corners(window, width, height):
    """View-window coordinates of every pixel's 4 corners: (H, W, 4, 2)."""
    x0, x1, y0, y1 = window
    xs = x0 + (x1 - x0) * np.arange(width + 1) / width
    ys = y0 + (y1 - y0) * np.arange(height + 1) / height
    corners = [(ys[j : j + height, None], xs[None, i : i + width]) for j in (0, 1) for i in (0, 1)]
    return np.stack([np.stack(np.broadcast_arrays(x, y), -1) for y, x in corners], axis=2)


def test_depth_is_the_distance_along_the_view_axis_not_along_the_ray():
    height = 7.5
    vertices, indices = grid(4, size=20.0)
    cam = camera((0, 0, height), (1, 0, 0), (0, 1, 0), (0, 0, 1), (-0.6, 0.6, -0.6, 0.6))
    job = make_job(vertices, indices, W, H, camera=cam, passes=("depth",), samples=4)
    _, passes, _ = render_with_passes(job, W, H)
    depth = passes["depth"][..., 0]
    # Every ray reaches the plane at camera-space z = 7.5, the corner rays after 1.3x that.
    assert np.allclose(depth, height, rtol=1e-5)
    assert set(passes) == {"depth"} and job.stats()["passes_computed"] == ["combined", "depth"]


def test_depth_of_a_receding_plane_lies_within_each_pixel_and_the_sky_is_far():
    # Looking at the z = 0 plane (|x|, |y| <= 20) from 2 above, 20 degrees down: the lower
    # rows see the plane at depths that grow up the image, the upper rows see the sky.
    tilt = math.radians(20)
    back = (0.0, -math.cos(tilt), math.sin(tilt))
    up = (0.0, math.sin(tilt), math.cos(tilt))
    window = (-0.5, 0.5, -0.5, 0.5)
    position = np.array([0.0, -10.0, 2.0])
    cam = camera(position, (1, 0, 0), up, back, window)
    vertices, indices = grid(4, size=20.0)
    job = make_job(vertices, indices, W, H, camera=cam, passes=("depth",), samples=2)
    _, passes, _ = render_with_passes(job, W, H)
    depth = passes["depth"][..., 0]
    corners = window_corners(window, W, H)
    d = (
        corners[..., :1] * np.array([1.0, 0.0, 0.0]) + corners[..., 1:] * np.array(up) - np.array(back)
    )  # (H, W, 4, 3), camera-space z of -1
    t = np.where(d[..., 2] < 0, -position[2] / np.where(d[..., 2] < 0, d[..., 2], -1.0), np.inf)
    hit = position + np.where(np.isfinite(t), t, 0.0)[..., None] * d
    on_plane = np.isfinite(t) & (np.abs(hit[..., 0]) <= 20) & (np.abs(hit[..., 1]) <= 20)
    inside = on_plane.all(axis=2)
    outside = ~on_plane.any(axis=2)
    assert inside.sum() > W * 8 and outside.sum() > W * 4
    lo, hi = np.min(np.where(on_plane, t, np.inf), axis=2), np.max(np.where(on_plane, t, 0), axis=2)
    assert np.all(depth[inside] >= lo[inside] * (1 - 1e-5)) and np.all(depth[inside] <= hi[inside] * (1 + 1e-5))
    assert np.all(depth[outside] == BACKGROUND_DEPTH)


def test_normal_pass_is_the_shading_normal_on_the_side_the_camera_sees():
    angle = math.radians(30)
    rotation = np.array([[1, 0, 0], [0, math.cos(angle), -math.sin(angle)], [0, math.sin(angle), math.cos(angle)]])
    vertices, indices = grid(4, size=1.5)
    vertices = (vertices @ rotation.T).astype(np.float32)
    normal = rotation @ np.array([0.0, 0.0, 1.0])
    view = ortho_down_camera(half_size=2.0)
    job = make_job(vertices, indices, W, H, camera=view, passes=("normal",), samples=4)
    _, passes, _ = render_with_passes(job, W, H)
    n = passes["normal"]
    length = np.linalg.norm(n, axis=-1)
    full = np.isclose(length, 1.0, atol=1e-5)
    empty = length == 0.0
    assert full.sum() > 200 and empty.sum() > 200, "the plane covers part of the image"
    assert np.allclose(n[full], normal, atol=1e-5)
    # Pixels on the plane's edge average the normal with the sky's zero: shorter, same direction.
    partial = ~full & ~empty
    assert partial.any() and np.allclose(n[partial] / length[partial, None], normal, atol=1e-4)
    assert np.all(length <= 1.0 + 1e-5)

    # Seen from below, the same plane shows its other side; custom corner normals are followed.
    below = ortho_down_camera(center=(0.0, 0.0, -10.0), half_size=2.0)
    below["back"] = np.array([0, 0, -1], np.float32)
    below["up"] = np.array([0, -1, 0], np.float32)
    job = make_job(vertices, indices, W, H, camera=below, passes=("normal",), lights=[])
    _, passes, _ = render_with_passes(job, W, H)
    n = passes["normal"]
    assert np.allclose(n[np.isclose(np.linalg.norm(n, axis=-1), 1.0)], -normal, atol=1e-5)
    custom = np.array([0.6, 0.0, 0.8])
    corner_normals = np.tile(custom, (3 * len(indices), 1)).astype(np.float32)
    job = make_job(vertices, indices, W, H, camera=view, passes=("normal",), corner_normals=corner_normals)
    _, passes, _ = render_with_passes(job, W, H)
    n = passes["normal"]
    assert np.allclose(n[np.isclose(np.linalg.norm(n, axis=-1), 1.0)], custom, atol=1e-5)


@pytest.mark.parametrize("ao_samples", [0, 3])
def test_ao_pass_of_an_open_plane_is_one_and_of_the_sky_zero(ao_samples):
    vertices, indices = plane_scene()
    job = make_job(
        vertices,
        indices,
        W,
        H,
        camera=ortho_down_camera(half_size=8.0),
        passes=("ao", "depth"),
        ao_samples=ao_samples,
        samples=4,
        ao_distance=3.0,
    )
    _, passes, _ = render_with_passes(job, W, H)
    assert passes["ao"].shape == (H, W, 3)
    sky = passes["depth"].reshape(H, W) == 1e10
    assert sky.any() and (~sky).any()
    # Cycles' convention: 1 where nothing occludes a surface, 0 on the sky.
    assert np.all(passes["ao"][~sky] == 1.0) and np.all(passes["ao"][sky] == 0.0)


@pytest.mark.parametrize("ao_samples", [0, 4])
def test_ao_pass_beside_a_wall_matches_the_closed_form(ao_samples):
    """A floor point at distance x from a tall wall, AO distance D: a cosine-weighted ray is
    a uniform point of the unit disk lifted up, and it reaches the wall within D when the
    point's coordinate toward the wall is at least a = x / D. The unoccluded fraction is
    1 - (acos a - a sqrt(1 - a^2)) / pi."""
    distance = 2.0
    floor = grid(8, size=10.0)
    wall_v, wall_i = grid(8, size=10.0)
    wall_v = wall_v[:, [2, 0, 1]] + np.array([0.0, 0.0, 10.0], np.float32)  # x = 0, z in [0, 20]
    vertices, indices = merge([floor, (wall_v, wall_i)])
    x0, x1 = 0.05, 2.45
    view = camera((0, 0, 5), (1, 0, 0), (0, 1, 0), (0, 0, 1), (x0, x1, -0.6, 0.6), orthographic=True)
    job = make_job(
        vertices,
        indices,
        48,
        12,
        camera=view,
        lights=[],
        passes=("ao",),
        ao_samples=ao_samples,
        ao_distance=distance,
        samples=64,
    )
    _, passes, _ = render_with_passes(job, 48, 12)
    ao = passes["ao"][..., 0].mean(axis=0)  # per column: one distance from the wall
    sub = (np.arange(48 * 16) + 0.5) / (48 * 16) * (x1 - x0) + x0
    a = np.clip(sub / distance, 0.0, 1.0)
    expected = (1.0 - (np.arccos(a) - a * np.sqrt(1.0 - a * a)) / np.pi).reshape(48, 16).mean(axis=1)
    # 64 samples of 2 (or 4) rays over 12 pixels per column: within 0.02 per column (0.008 seen).
    assert np.abs(ao - expected).max() < 0.02, np.abs(ao - expected).max()
    assert abs((ao - expected).mean()) < 0.003
    assert ao[0] < 0.6 and np.all(ao[sub.reshape(48, 16)[:, 0] > distance] == 1.0)


def test_passes_that_are_off_are_not_computed_and_the_ao_pass_traces_its_own_rays():
    vertices, indices = plane_scene()  # fills the 4 x 4 view: every camera ray hits
    samples = 2
    stats = {}
    for passes, ao_samples in (((), 0), (("depth", "normal"), 0), (("ao",), 0), (("ao",), 3), ((), 3)):
        job = make_job(vertices, indices, W, H, passes=passes, ao_samples=ao_samples, samples=samples)
        _, buffers, _ = render_with_passes(job, W, H)
        assert set(buffers) == set(passes)
        stats[passes, ao_samples] = job.stats()
    off = stats[(), 0]
    assert off["passes_computed"] == ["combined"] and "ao" not in off["ray_types"]
    assert "AO pass: off (no AO rays are traced for it)" in off["left_out"]
    assert any(r.startswith("AO rays:") for r in off["left_out"])
    assert "ao" not in stats[("depth", "normal"), 0]["ray_types"]
    assert stats[("depth", "normal"), 0]["rays"] == off["rays"]
    # The AO pass with AO shading off: 2 rays per camera hit and sample, as AO rays on the
    # coupled dispatcher's AO route, and nothing else changes.
    only_pass = stats[("ao",), 0]
    assert only_pass["ray_types"]["ao"]["rays"] == AO_PASS_RAYS * W * H * samples
    ao_route = tandem_core.route("coupled", "ao", False)
    assert {(r["tree"], r["mode"]) for r in only_pass["ray_types"]["ao"]["routes"]} == {ao_route}
    assert not any(r.startswith("AO rays:") for r in only_pass["left_out"])
    assert only_pass["rays"] == off["rays"] + AO_PASS_RAYS * W * H * samples
    # With AO shading on, the diffuse hits' own AO rays serve the pass: no extra rays.
    assert stats[("ao",), 3]["ray_types"]["ao"]["rays"] == stats[(), 3]["ray_types"]["ao"]["rays"] == 3 * W * H * 2


def test_combined_is_the_same_with_passes_on_and_passes_do_not_depend_on_threads_tiles_or_strategy():
    reference, _ = render_showcase("coupled")
    renders = []
    for threads, tile, strategy in ((1, 32, "coupled"), (2, 24, "coupled"), (2, 16, "bsp"), (1, 7, "bvh")):
        image, passes, stats = _showcase_with_passes(strategy, threads, tile)
        assert np.array_equal(image, reference), (threads, tile, strategy)
        renders.append(passes)
    first = renders[0]
    assert set(first) == {"depth", "normal", "ao"} and stats["passes_computed"] == ["combined", "depth", "normal", "ao"]
    assert first["ao"].min() >= 0.0 and first["ao"].max() == 1.0 and first["ao"].mean() < 0.95
    for other in renders[1:]:
        for name in first:
            assert np.array_equal(other[name], first[name]), name


def _showcase_with_passes(strategy, threads, tile, region=None, size=64):
    from test_coupled import SHOWCASE_MATERIALS, perspective_camera, showcase

    vertices, indices, materials = showcase()
    job = make_job(
        vertices,
        indices,
        size,
        size,
        camera=perspective_camera((-5.0, -6.0, 4.0), (1.0, 0.0, 1.0)),
        lights=[((0.0, -2.0, 5.0), (40.0, 40.0, 40.0)), ((-3.0, 3.0, 4.0), (20.0, 15.0, 10.0))],
        base_colors=SHOWCASE_MATERIALS["base_colors"],
        triangle_material=materials,
        metallic=np.array(SHOWCASE_MATERIALS["metallic"], np.float32),
        transmission=np.array(SHOWCASE_MATERIALS["transmission"], np.float32),
        ior=np.array(SHOWCASE_MATERIALS["ior"], np.float32),
        emission=np.array(SHOWCASE_MATERIALS["emission"], np.float32),
        strategy=strategy,
        threads=threads,
        tile_size=tile,
        samples=2,
        max_depth=2,
        ao_samples=4,
        ao_distance=3.0,
        gi_bounces=1,
        passes=("depth", "normal", "ao"),
        region=region,
    )
    image, passes, coverage = render_with_passes(job, size, size)
    stats = job.stats()
    stats["coverage"] = coverage
    return image, passes, stats


def test_a_region_traces_only_its_pixels_and_matches_the_whole_render_there():
    whole, whole_passes, _ = _showcase_with_passes("coupled", 1, 32)
    x, y, w, h = 10, 5, 37, 29
    image, passes, stats = _showcase_with_passes("coupled", 2, 16, region=(x, y, w, h))
    inside = np.zeros((64, 64), bool)
    inside[y : y + h, x : x + w] = True
    assert np.all(stats["coverage"][inside] == 1) and np.all(stats["coverage"][~inside] == 0)
    assert np.array_equal(image[inside], whole[inside])
    for name, values in passes.items():
        assert np.array_equal(values[inside], whole_passes[name][inside]), name
    assert stats["primary_rays"] == w * h * 2 and stats["region"] == (x, y, w, h)
    assert stats["tiles_total"] == math.ceil(w / 16) * math.ceil(h / 16)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"passes": ("depth", "albedo")}, "unknown pass 'albedo'"),
        ({"passes": "depth"}, "sequence of pass names"),
        ({"passes": (1,)}, "strings"),
        ({"region": (0, 0, 0, 4)}, "region"),
        ({"region": (30, 0, 4, 4)}, "inside the 32x32 image"),
        ({"region": (0, 0, 4)}, "region"),
        ({"region": (0.5, 0, 4, 4)}, "whole pixels"),
    ],
)
def test_bad_passes_and_regions_raise_value_error(override, message):
    vertices, indices = plane_scene()
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, W, H, **override)


def test_pass_names_are_exported():
    assert tandem_core.PASS_NAMES == ("depth", "normal", "ao")
    vertices, indices = merge([grid(2, size=1.0), box((-0.2, -0.2, 0.0), (0.2, 0.2, 0.3))])
    job = make_job(vertices, indices, 8, 8, passes=list(tandem_core.PASS_NAMES))
    image, _ = render_image(job, 8, 8)
    assert np.isfinite(image).all()
