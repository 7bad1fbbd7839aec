"""Render passes in headless Blender: the view layer's Depth, Normal and Ambient Occlusion
toggles make Tandem compute those passes into Blender's render result (and a multilayer
EXR), with Cycles' meaning, checked against closed forms and against Cycles' own passes
in the same process; passes that are off are not computed."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import WORLD, layer_pass, render_to_layers, use_cycles  # noqa: E402

import addon  # noqa: E402
from addon import passes, session  # noqa: E402
from tools import blender_scenes  # noqa: E402

AO_PASS_RAYS = 2  # kAoPassRays in native/src/render/settings.h


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


def _scene(size=(32, 32)):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    blender_scenes._set_world(WORLD)
    scene.render.engine = "TANDEM"
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.tandem.samples = 4
    return scene


def _quad(name, corners, material=None):
    material = material or bpy.data.materials.get("Grey") or blender_scenes._principled("Grey", (0.5, 0.5, 0.5))
    return blender_scenes._add_mesh_object(name, corners, [(0, 1, 2, 3)], material)


def _turn_on(scene, *toggles):
    for toggle in toggles:
        setattr(scene.view_layers[0], toggle, True)


def _plane_below_a_perspective_camera(height=5.0, half=1.0):
    """A 2 x 2 plane at z = 0 under a 50 mm camera 5 above, looking straight down: the plane
    fills the middle of the image, the sky the rest."""
    scene = _scene()
    _quad("Plane", [(-half, -half, 0), (half, -half, 0), (half, half, 0), (-half, half, 0)])
    blender_scenes._add_camera((0, 0, height), (0, 0, 0), (0, 1, 0), lens=50.0)
    return scene


def test_passes_follow_the_view_layer_and_land_in_the_render_result(tmp_path):
    scene = _plane_below_a_perspective_camera()
    channels = render_to_layers(scene, tmp_path / "off.exr")
    assert {name.split(".")[1] for name in channels} == {"Combined"}
    assert session.LAST_STATS["passes_computed"] == ["combined"]
    assert "ao" not in session.LAST_STATS["ray_types"]
    assert {"depth pass: off", "normal pass: off"} <= set(session.LAST_STATS["left_out"])

    _turn_on(scene, "use_pass_z", "use_pass_normal", "use_pass_ambient_occlusion")
    channels = render_to_layers(scene, tmp_path / "on.exr")
    # Cycles' pass names and channels, so compositor setups work with either engine.
    assert {name.split(".", 1)[1] for name in channels} == {
        "Combined.R", "Combined.G", "Combined.B", "Combined.A", "Depth.Z",
        "Normal.X", "Normal.Y", "Normal.Z",
        "Ambient Occlusion.R", "Ambient Occlusion.G", "Ambient Occlusion.B",
    }  # fmt: skip
    assert session.LAST_STATS["passes_computed"] == ["combined", "depth", "normal", "ao"]
    assert [p.name for p in passes.enabled(scene.view_layers[0])] == ["Depth", "Normal", "Ambient Occlusion"]
    assert not [r for r in session.LAST_REPORTS if r[0] == "ERROR"]


def test_depth_and_normal_match_the_geometry_and_cycles(tmp_path):
    height = 5.0
    scene = _plane_below_a_perspective_camera(height)
    _turn_on(scene, "use_pass_z", "use_pass_normal")
    tandem = render_to_layers(scene, tmp_path / "tandem.exr")
    depth = layer_pass(tandem, "Depth", "Z")[..., 0]
    normal = layer_pass(tandem, "Normal", "XYZ")
    length = np.linalg.norm(normal, axis=-1)
    plane = np.isclose(length, 1.0, atol=1e-5)  # every sample saw the plane
    sky = length == 0.0
    assert plane.sum() > 200 and sky.sum() > 200
    # Distance along the view axis: 5 at every pixel of the plane, although the rays to
    # the plane's corners are 1.03x longer; the sky is 1e10 away, as in Cycles.
    assert np.allclose(depth[plane], height, rtol=1e-4)
    assert np.all(depth[sky] == 1e10)
    assert np.allclose(normal[plane], (0.0, 0.0, 1.0), atol=1e-6)

    use_cycles(scene, 16)
    cycles = render_to_layers(scene, tmp_path / "cycles.exr")
    cycles_depth = layer_pass(cycles, "Depth", "Z")[..., 0]
    cycles_normal = layer_pass(cycles, "Normal", "XYZ")
    # Away from the plane's edge (where the two engines' samples fall differently):
    inner, outer = _eroded(plane), _eroded(sky)
    assert np.allclose(cycles_depth[inner], depth[inner], rtol=1e-4)
    assert np.all(cycles_depth[outer] == depth[outer])
    assert np.allclose(cycles_normal[inner], normal[inner], atol=1e-4)
    assert np.all(cycles_normal[outer] == 0.0)


def test_depth_looks_through_alpha_below_the_view_layers_alpha_threshold(tmp_path):
    """An alpha 0.3 plane 1 above the plane: below the View Layer's Alpha Threshold (0.5)
    the Depth pass is the plane's behind it (5), at threshold 0 the alpha plane's own (4)."""
    scene = _plane_below_a_perspective_camera()
    veil = blender_scenes._principled("Veil", (0.9, 0.9, 0.9), alpha=0.3)
    _quad("Veil", [(-3, -3, 1), (3, -3, 1), (3, 3, 1), (-3, 3, 1)], veil)
    _turn_on(scene, "use_pass_z")
    depths = {}
    for threshold in (0.5, 0.0):
        scene.view_layers[0].pass_alpha_threshold = threshold
        depths[threshold] = layer_pass(render_to_layers(scene, tmp_path / f"{threshold}.exr"), "Depth", "Z")[..., 0]
    centre = depths[0.5][12:20, 12:20]
    assert np.allclose(centre, 5.0, rtol=1e-4)
    assert np.allclose(depths[0.0], 4.0, rtol=1e-4)


def _eroded(mask):
    """The pixels of `mask` whose 8 neighbours are in it too."""
    inner = mask.copy()
    inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = False
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inner &= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    return inner


def test_normal_pass_of_a_tilted_plane_is_its_world_normal_on_the_seen_side(tmp_path):
    scene = _plane_below_a_perspective_camera()
    plane = bpy.data.objects["Plane"]
    plane.rotation_euler = (math.radians(30), 0.0, 0.0)
    _turn_on(scene, "use_pass_normal")
    expected = np.array([0.0, -math.sin(math.radians(30)), math.cos(math.radians(30))])
    normal = layer_pass(render_to_layers(scene, tmp_path / "up.exr"), "Normal", "XYZ")
    full = np.isclose(np.linalg.norm(normal, axis=-1), 1.0, atol=1e-5)
    assert full.sum() > 100 and np.allclose(normal[full], expected, atol=1e-5)
    plane.rotation_euler = (math.radians(180 + 30), 0.0, 0.0)  # now the camera sees its back
    normal = layer_pass(render_to_layers(scene, tmp_path / "down.exr"), "Normal", "XYZ")
    full = np.isclose(np.linalg.norm(normal, axis=-1), 1.0, atol=1e-5)
    assert full.sum() > 100 and np.allclose(normal[full], expected, atol=1e-5)


def _floor_and_wall(distance):
    """A floor at z = 0 and a 20 m high wall at x = 0; an orthographic camera looks straight
    down at the floor beside the wall, x in [0.05, 2.45]; AO distance `distance` for both
    engines (Tandem's setting, Cycles' world distance)."""
    scene = _scene(size=(48, 12))
    _quad("Floor", [(-10, -10, 0), (10, -10, 0), (10, 10, 0), (-10, 10, 0)])
    _quad("Wall", [(0, -10, 0), (0, 10, 0), (0, 10, 20), (0, -10, 20)])
    camera = blender_scenes._add_camera((1.25, 0, 5), (1.25, 0, 0), (0, 1, 0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 2.4
    scene.tandem.ao_distance = distance
    scene.world.light_settings.distance = distance
    _turn_on(scene, "use_pass_ambient_occlusion")
    return scene


def _wall_ao_closed_form(distance, x0=0.05, x1=2.45, columns=48):
    """Unoccluded fraction at distance x from the wall, 1 - (acos a - a sqrt(1 - a^2)) / pi
    with a = x / D (see test_render_passes.py), averaged over each pixel column."""
    x = (np.arange(columns * 16) + 0.5) / (columns * 16) * (x1 - x0) + x0
    a = np.clip(x / distance, 0.0, 1.0)
    return (1.0 - (np.arccos(a) - a * np.sqrt(1.0 - a * a)) / np.pi).reshape(columns, 16).mean(axis=1)


@pytest.mark.parametrize("ao_samples", [0, 2])
def test_ao_pass_beside_a_wall_matches_the_closed_form_and_cycles(tmp_path, ao_samples):
    distance = 2.0
    scene = _floor_and_wall(distance)
    scene.tandem.samples = 64
    scene.tandem.ao_samples = ao_samples
    tandem = layer_pass(render_to_layers(scene, tmp_path / "tandem.exr"), "Ambient Occlusion", "RGB")
    stats = session.LAST_STATS
    expected = _wall_ao_closed_form(distance)
    assert np.all(tandem[..., 0] == tandem[..., 1]) and np.all(tandem[..., 1] == tandem[..., 2]), "grey"
    tandem_columns = tandem[..., 0].mean(axis=0)
    assert np.abs(tandem_columns - expected).max() < 0.03
    rays_per_hit = ao_samples or AO_PASS_RAYS
    assert stats["ray_types"]["ao"]["rays"] == rays_per_hit * 48 * 12 * 64

    use_cycles(scene, 256)
    cycles = layer_pass(render_to_layers(scene, tmp_path / "cycles.exr"), "Ambient Occlusion", "RGB")
    cycles_columns = cycles[..., 0].mean(axis=0)
    # Cycles' AO pass has the same meaning (its rays as long as the world's AO distance).
    assert np.abs(cycles_columns - expected).max() < 0.03
    assert tandem[..., 0].mean() == pytest.approx(cycles[..., 0].mean(), rel=0.02)
    near = slice(0, 12)  # the darkest quarter, next to the wall
    assert tandem[:, near, 0].mean() == pytest.approx(cycles[:, near, 0].mean(), rel=0.03)


def test_ao_pass_of_an_open_plane_is_one_and_of_the_sky_zero_as_in_cycles(tmp_path):
    scene = _plane_below_a_perspective_camera()
    _turn_on(scene, "use_pass_ambient_occlusion")
    ao = layer_pass(render_to_layers(scene, tmp_path / "tandem.exr"), "Ambient Occlusion", "RGB")
    use_cycles(scene, 16)
    cycles = layer_pass(render_to_layers(scene, tmp_path / "cycles.exr"), "Ambient Occlusion", "RGB")
    centre = cycles[12:20, 12:20]
    assert np.allclose(centre, 1.0) and np.all(ao[12:20, 12:20] == 1.0)
    # The sky: 0 in both (Cycles writes AO at surface hits only).
    assert np.all(cycles[0, 0] == 0.0) and np.all(ao[0, 0] == 0.0)
    assert ao.min() == 0.0 and ao.max() == 1.0  # pixels on the plane's edge lie between


def test_the_ao_pass_leaves_the_image_as_it_is(tmp_path):
    scene = _floor_and_wall(2.0)
    blender_scenes._add_point_light("Light", (1.0, 0.0, 3.0), 200.0)
    scene.tandem.ao_samples = 1
    scene.tandem.gi_bounces = 1
    with_pass = render_to_layers(scene, tmp_path / "on.exr")
    scene.view_layers[0].use_pass_ambient_occlusion = False
    without = render_to_layers(scene, tmp_path / "off.exr")
    combined = [layer_pass(c, "Combined", "RGBA") for c in (with_pass, without)]
    assert combined[0][..., :3].max() > 0.0 and np.array_equal(combined[0], combined[1])
