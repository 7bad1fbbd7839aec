"""What a render writes, in headless Blender: border (region) renders that trace only the
region and match the whole render there (cropped or not), the resolution percentage, and
animations (render(animation=True), what `blender -b file.blend -E TANDEM -a` runs)."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import layer_pass, plane_under_light, render_to_layers, render_to_pixels  # noqa: E402

import addon  # noqa: E402
from addon import session  # noqa: E402
from tools import blender_scenes  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


def _busy_scene():
    """The lit plane with a blocker, AO and every pass on: shadows, occlusion and edges."""
    scene = plane_under_light(watts=300.0, height=3.0)
    blender_scenes._add_mesh_object(
        "Blocker", *blender_scenes._box((-0.6, -0.4, 0.0), (0.3, 0.5, 0.8)), bpy.data.materials["Grey"]
    )
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.tandem.ao_samples = 1
    scene.tandem.ao_distance = 1.0
    scene.tandem.seed = 7
    layer = scene.view_layers[0]
    layer.use_pass_z = layer.use_pass_normal = layer.use_pass_ambient_occlusion = True
    return scene


PASSES = (("Combined", "RGBA"), ("Depth", "Z"), ("Normal", "XYZ"), ("Ambient Occlusion", "RGB"))


@pytest.mark.parametrize("crop", [True, False])
def test_border_render_traces_only_the_region_and_matches_the_whole_render(tmp_path, crop):
    scene = _busy_scene()
    whole = render_to_layers(scene, tmp_path / "whole.exr")
    whole_rays = session.LAST_STATS["primary_rays"]
    render = scene.render
    render.use_border = True
    render.border_min_x, render.border_max_x = 0.2, 0.73
    render.border_min_y, render.border_max_y = 0.3, 0.9
    render.use_crop_to_border = crop
    region = render_to_layers(scene, tmp_path / "region.exr")
    # Blender's region: border * size, truncated: x in [12, 46), y in [14, 43).
    x0, x1, y0, y1 = 12, 46, 14, 43
    stats = session.LAST_STATS
    assert stats["region"] == (x0, y0, x1 - x0, y1 - y0)
    assert stats["primary_rays"] == (x1 - x0) * (y1 - y0) * scene.tandem.samples < whole_rays / 2
    assert stats["tiles_done"] == stats["tiles_total"] and not session.LAST_REPORTS
    for name, chan_ids in PASSES:
        full = layer_pass(whole, name, chan_ids)
        part = layer_pass(region, name, chan_ids)
        if crop:
            assert part.shape[:2] == (y1 - y0, x1 - x0)
            assert np.array_equal(part, full[y0:y1, x0:x1]), name
        else:
            assert part.shape == full.shape
            assert np.array_equal(part[y0:y1, x0:x1], full[y0:y1, x0:x1]), name
            outside = np.ones(full.shape[:2], bool)
            outside[y0:y1, x0:x1] = False
            # Blender fills the rest of the frame: 0, and for Depth its own far value (1e11).
            if name == "Depth":
                assert np.all(part[outside] >= 1e10)
            else:
                assert np.all(part[outside] == 0.0), name
    combined = layer_pass(region, "Combined", "RGBA")
    assert combined[..., :3].std() > 0.01, "the region shows the shadow's edge"


def test_border_covering_the_frame_is_the_whole_render(tmp_path):
    scene = _busy_scene()
    whole = render_to_pixels(scene, tmp_path / "whole.exr")
    scene.render.use_border = True
    scene.render.border_min_x = scene.render.border_min_y = 0.0
    scene.render.border_max_x = scene.render.border_max_y = 1.0
    assert np.array_equal(render_to_pixels(scene, tmp_path / "border.exr"), whole)
    assert session.LAST_STATS["region"] == (0, 0, 64, 48)


def test_resolution_percentage_halves_the_image_with_the_right_pixels(tmp_path):
    watts, height, albedo, half = 100.0, 2.0, 0.5, 2.0
    scene = plane_under_light(watts, height, albedo, ortho_half=half)
    scene.render.resolution_x = scene.render.resolution_y = 64
    scene.render.resolution_percentage = 50
    scene.tandem.samples = 64
    pixels = render_to_pixels(scene, tmp_path)
    assert pixels.shape == (32, 32, 4) and session.LAST_STATS["width"] == session.LAST_STATS["height"] == 32
    # Each of the 32 x 32 pixels covers 1/8 x 1/8 of the 4 x 4 view: the mean over it of
    # albedo / pi * (P / 4 pi) * h / d^3 (16 x 16 points per pixel).
    sub = 16
    xs = (np.arange(32 * sub) + 0.5) / (32 * sub) * 2 * half - half
    x, y = np.meshgrid(xs, xs, indexing="xy")
    d = np.sqrt(x**2 + y**2 + height**2)
    radiance = albedo / math.pi * watts / (4 * math.pi) * height / d**3
    expected = radiance.reshape(32, sub, 32, sub).mean(axis=(1, 3))
    assert np.allclose(pixels[..., 0], expected, rtol=5e-3)
    assert np.all(pixels[..., 3] == 1.0)


def test_resolution_percentage_rounds_as_blender_does(tmp_path):
    # 100 x 60 at 29 %: Blender's 2900 // 100 = 29 and 1740 // 100 = 17 (29 % as a float
    # times 100 is 28.999..., one pixel short of Blender's render result).
    scene = plane_under_light(ortho_half=8.0)
    scene.render.resolution_x, scene.render.resolution_y = 100, 60
    scene.render.resolution_percentage = 29
    pixels = render_to_pixels(scene, tmp_path)
    assert pixels.shape == (17, 29, 4)
    assert (session.LAST_STATS["width"], session.LAST_STATS["height"]) == (29, 17)
    assert np.all(pixels[..., 3] == 1.0), "every pixel of Blender's result is rendered"


def _animated_scene():
    """The lit plane with a cube that moves from x = -1 (frame 1) to x = 1 (frame 3)."""
    scene = plane_under_light()
    bpy.ops.mesh.primitive_cube_add(size=0.8, location=(-1.0, 0.0, 0.4))
    cube = bpy.context.active_object
    cube.data.materials.append(bpy.data.materials["Grey"])
    cube.keyframe_insert("location", frame=1)
    cube.location.x = 1.0
    cube.keyframe_insert("location", frame=3)
    scene.frame_start, scene.frame_end = 1, 2
    return scene, cube


def test_animation_renders_every_frame_of_the_range(tmp_path):
    scene, cube = _animated_scene()
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(tmp_path / "anim_####")
    bpy.ops.render.render(animation=True)
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == ["anim_0001.exr", "anim_0002.exr"]
    assert scene.frame_current == 1, "Blender puts the current frame back"
    frames = []
    for name in written:
        image = bpy.data.images.load(str(tmp_path / name))
        try:
            values = np.empty(image.size[0] * image.size[1] * 4, np.float32)
            image.pixels.foreach_get(values)
        finally:
            bpy.data.images.remove(image)
        frames.append(values.reshape(32, 32, 4))
    assert session.LAST_STATS["triangles"] == 2 + 12
    # The cube moved by 1 (a quarter of the view) between the frames: the images differ
    # where it was and where it went, and agree far from it.
    difference = np.abs(frames[0] - frames[1])[..., :3].max(axis=-1)
    assert difference[:, 4:10].max() > 0.01 and difference[:, 16:24].max() > 0.01
    assert cube.location.x == pytest.approx(-1.0)
