"""The Tandem engine inside headless Blender (the bpy module): what it renders, in
Cycles' units, streamed through Blender's render result; cancellation; errors."""

import math
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import WORLD, plane_under_light, render_to_pixels  # noqa: E402

import addon  # noqa: E402
from addon import session  # noqa: E402
from addon.export import ExportError, export_scene  # noqa: E402
from addon.export.camera import export_camera  # noqa: E402
from tools import blender_scenes  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


def test_engine_is_available_as_tandem():
    scene = plane_under_light()
    assert scene.render.engine == "TANDEM"
    assert hasattr(scene, "tandem") and scene.tandem.samples == 4


def test_point_light_in_watts_gives_cycles_radiance(tmp_path):
    watts, height, albedo = 100.0, 2.0, 0.5
    scene = plane_under_light(watts, height, albedo)
    pixels = render_to_pixels(scene, tmp_path)
    # Cycles: a point light of P watts has intensity P / (4 pi) W/sr; a Lambertian surface
    # straight below at distance h reflects albedo / pi * I / h^2.
    expected = albedo / math.pi * watts / (4 * math.pi) / height**2
    centre = pixels[15:17, 15:17, :3]
    assert np.allclose(centre, expected, rtol=0.01)
    # Radiance falls off away from the centre: the corners get (h/d)^3 of it.
    d = math.hypot(1.9375, 1.9375, height)
    assert pixels[0, 0, 0] == pytest.approx(expected * (height / d) ** 3, rel=0.03)
    stats = session.LAST_STATS
    assert stats["triangles"] == 2 and stats["lights"] == 1
    assert stats["tiles_done"] == stats["tiles_total"]


def test_background_is_the_world_colour_and_alpha_follows_film_transparent(tmp_path):
    scene = plane_under_light(ortho_half=8.0)
    pixels = render_to_pixels(scene, tmp_path)
    assert np.allclose(pixels[0, 0], (*WORLD, 1.0), atol=1e-6)
    assert pixels[16, 16, 0] > 0.1
    scene.render.film_transparent = True
    pixels = render_to_pixels(scene, tmp_path)
    assert pixels[0, 0, 3] == 0.0 and pixels[16, 16, 3] == 1.0


def test_demo_scene_renders_its_objects(tmp_path):
    scene = blender_scenes.build_demo_scene()
    scene.render.engine = "TANDEM"
    scene.render.resolution_x, scene.render.resolution_y = 160, 90
    scene.tandem.samples = 1
    pixels = render_to_pixels(scene, tmp_path)
    stats = session.LAST_STATS
    assert stats["triangles"] > 10000 and stats["lights"] == 2
    assert stats["instances"] == 6
    # Rows are bottom-up. Suzanne (orange) left of centre.
    suzanne = pixels[45, 50, :3]
    assert suzanne[0] > 2 * suzanne[2], f"expected orange at Suzanne, got {suzanne}"
    assert np.isfinite(pixels).all()
    # The mirror and the glass sphere make secondary rays; the demo sets 4 levels.
    assert stats["ray_types"]["secondary"]["rays"] > 0 and scene.tandem.max_depth == 4
    assert stats["strategy"] == "coupled" and stats["trees"]["bvh"]["built"]


def test_cancel_stops_rendering_promptly(monkeypatch, tmp_path):
    scene = plane_under_light()
    scene.render.resolution_x = scene.render.resolution_y = 1024
    scene.tandem.samples = 4096
    monkeypatch.setattr(session, "cancel_requested", lambda engine: True)
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    elapsed = time.perf_counter() - t0
    assert session.LAST_STATS["cancelled"]
    assert session.LAST_STATS["tiles_done"] < session.LAST_STATS["tiles_total"]
    assert elapsed < 2.0, f"a cancelled render took {elapsed:.2f} s"


def test_nothing_to_render_is_reported_as_an_error():
    scene = plane_under_light()
    bpy.data.objects.remove(bpy.data.objects["Plane"])
    with pytest.raises(RuntimeError, match="nothing to render"):
        bpy.ops.render.render(write_still=False)
    assert scene.camera is not None


def test_export_without_camera_raises_a_clear_error():
    scene = plane_under_light()
    scene.camera = None
    with pytest.raises(ExportError, match="no active camera"):
        export_camera(scene, 32, 32)


def test_shared_meshes_are_exported_once_and_modifiers_are_applied():
    scene = plane_under_light()
    plane = bpy.data.objects["Plane"]
    twin = plane.copy()  # a linked duplicate: same mesh datablock
    twin.location.z = 1.0
    scene.collection.objects.link(twin)
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0, 0, 0.5))
    cube = bpy.context.active_object
    subdivision = cube.modifiers.new("Subdivision", type="SUBSURF")
    subdivision.levels = subdivision.render_levels = 2
    depsgraph = bpy.context.evaluated_depsgraph_get()
    exported = export_scene(depsgraph, 32, 32)
    assert exported.mesh.instances == 3 and exported.mesh.unique_meshes == 2
    # plane and twin: 2 triangles each; cube at subdivision level 2: 6 * 16 quads.
    assert exported.mesh.triangle_count == 2 + 2 + 6 * 16 * 2
    z = exported.mesh.vertices[:, 2]
    assert np.isclose(z, 1.0).sum() >= 4, "the twin is exported at its own transform"


def test_unmodelled_principled_inputs_are_reported_once_per_material():
    scene = plane_under_light()
    material = bpy.data.materials["Grey"]
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.inputs["Coat Weight"].default_value = 0.5
    bsdf.inputs["Anisotropic"].default_value = 0.3
    bsdf.inputs["Specular Tint"].default_value = (1.0, 0.5, 0.5, 1.0)
    geometry = material.node_tree.nodes.new("ShaderNodeNewGeometry")  # its Normal: not read
    material.node_tree.links.new(geometry.outputs["Normal"], bsdf.inputs["Normal"])
    scene.collection.objects.link(bpy.data.objects["Plane"].copy())  # a second user of the material
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    notes = [w for w in exported.warnings if "'Grey'" in w]
    # Rough metal with Blender's default Multiscatter GGX is modelled (its energy
    # compensation); the rest set here is left out.
    assert len(notes) == 1, notes
    for left_out in ("coat", "anisotropy", "specular tint", "normal input"):
        assert left_out in notes[0], notes
    assert "multiscatter" not in notes[0], notes
    arrays = exported.materials.arrays()
    assert arrays["metallic"][1] == 1.0 and arrays["roughness"][1] == pytest.approx(0.5)
    assert arrays["multiscatter"].dtype == bool and arrays["multiscatter"][1] and not arrays["multiscatter"][0]
    bsdf.distribution = "GGX"
    assert not export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32).materials.arrays()["multiscatter"][1]
    # Rough glass with Multiscatter GGX is modelled too.
    bsdf.inputs["Metallic"].default_value = 0.0
    bsdf.inputs["Transmission Weight"].default_value = 1.0
    bsdf.distribution = "MULTI_GGX"
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    notes = [w for w in exported.warnings if "'Grey'" in w]
    assert len(notes) == 1 and "multiscatter" not in notes[0] and exported.materials.arrays()["multiscatter"][1]
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.inputs["Transmission Weight"].default_value = 0.0
    bsdf.distribution = "GGX"
    bsdf.inputs["Coat Weight"].default_value = 0.0
    bsdf.inputs["Anisotropic"].default_value = 0.0
    bsdf.inputs["Specular Tint"].default_value = (1.0, 1.0, 1.0, 1.0)
    material.node_tree.nodes.remove(geometry)
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert not [w for w in exported.warnings if "'Grey'" in w]
    bsdf.inputs["Metallic"].default_value = 0.0
    bsdf.distribution = "MULTI_GGX"  # no metal or glass: the distribution changes nothing
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert not [w for w in exported.warnings if "'Grey'" in w]


def test_blender_default_material_exports_its_specular_layer_without_a_warning():
    """A new material's Principled BSDF (Specular IOR Level 0.5, IOR 1.5, roughness 0.5,
    Multiscatter GGX) is inside Tandem's model: its layer is exported and nothing warned.
    Specular Tint tints the layer; on metal or glass, where Cycles tints them too, it is
    reported as left out."""
    plane_under_light()
    material = bpy.data.materials.new("Default")
    if material.node_tree is None:  # Blender < 5 creates materials without nodes
        material.use_nodes = True
    bpy.data.objects["Plane"].data.materials[0] = material
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Specular Tint"].default_value = (1.0, 0.5, 0.25, 1.0)
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert not [w for w in exported.warnings if "'Default'" in w], exported.warnings
    arrays = exported.materials.arrays()
    index = exported.materials.names.index("Default")
    assert arrays["specular_ior_level"][index] == pytest.approx(0.5)
    assert arrays["specular_ior_level"][0] == 0.0  # the default surface: a plain diffuse, as Cycles'
    assert arrays["specular_tint"][index] == pytest.approx([1.0, 0.5, 0.25])
    assert arrays["roughness"][index] == pytest.approx(0.5) and arrays["multiscatter"][index]
    bsdf.inputs["Metallic"].default_value = 0.5
    notes = [w for w in export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32).warnings if "'Default'" in w]
    assert len(notes) == 1 and "specular tint on metal and glass" in notes[0], notes


def test_emission_shader_is_exported_as_an_emitter_and_its_sampling_setting_is_read():
    """A material whose surface is an Emission shader emits Color * Strength and reflects
    nothing; Cycles' Emission Sampling None keeps it from being sampled as a light."""
    plane_under_light()
    material = blender_scenes._emission_material("Lamp", (1.0, 0.5, 0.25), 4.0)
    bpy.data.objects["Plane"].data.materials[0] = material
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert not [w for w in exported.warnings if "'Lamp'" in w], exported.warnings
    arrays = exported.materials.arrays()
    index = exported.materials.names.index("Lamp")
    assert arrays["emission"][index] == pytest.approx([4.0, 2.0, 1.0])
    assert arrays["base_colors"][index] == pytest.approx([0.0, 0.0, 0.0]) and arrays["emission_sampling"][index]
    material.cycles.emission_sampling = "NONE"
    arrays = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32).materials.arrays()
    assert not arrays["emission_sampling"][index]


def test_bump_map_correction_is_exported_per_material():
    """Cycles' Bump Map Correction (on by default) goes to the native materials as it is set."""
    plane_under_light()
    material = bpy.data.objects["Plane"].data.materials[0]
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    index = exported.materials.names.index(material.name)
    assert exported.materials.arrays()["bump_map_correction"][index]
    material.cycles.use_bump_map_correction = False
    arrays = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32).materials.arrays()
    # The default material (index 0) keeps Cycles' default.
    assert not arrays["bump_map_correction"][index] and arrays["bump_map_correction"][0]


def test_object_ray_visibility_is_reported_as_not_modelled():
    plane_under_light()
    assert not [w for w in export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32).warnings if "visibility" in w]
    bpy.data.objects["Plane"].visible_camera = False
    notes = [w for w in export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32).warnings if "visibility" in w]
    assert len(notes) == 1 and "'Plane'" in notes[0], notes


def test_shadow_terminator_geometry_offset_is_exported_per_triangle():
    """Each smooth triangle carries its object's Geometry Offset (Cycles' 0.1 by default), a
    flat one none (as Cycles: its round surface is its own plane); the Shading Offset, not
    modelled, is reported."""
    plane_under_light()
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert exported.mesh.terminator_offset.shape == (exported.mesh.triangle_count,)
    assert not exported.mesh.terminator_offset.any()  # the plane is flat
    plane = bpy.data.objects["Plane"]
    blender_scenes.shade_smooth(plane)
    assert np.allclose(export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32).mesh.terminator_offset, 0.1)
    plane.shadow_terminator_geometry_offset = 0.3
    plane.shadow_terminator_shading_offset = 0.2
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert np.allclose(exported.mesh.terminator_offset, 0.3)
    assert [w for w in exported.warnings if "shading offset" in w and "'Plane'" in w], exported.warnings


def test_principled_roughness_and_alpha_are_exported_and_linked_ones_warned():
    plane_under_light()
    material = bpy.data.materials["Grey"]
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Transmission Weight"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = 0.3
    bsdf.inputs["Alpha"].default_value = 0.25
    bsdf.distribution = "GGX"
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    arrays = exported.materials.arrays()
    assert arrays["roughness"][1] == pytest.approx(0.3) and arrays["alpha"][1] == pytest.approx(0.25)
    assert arrays["roughness"].dtype == np.float32 and arrays["alpha"][0] == 1.0  # the default material
    assert not [w for w in exported.warnings if "'Grey'" in w]
    # A Magic texture on Alpha is not read: its unlinked value is used, with a warning.
    noise = material.node_tree.nodes.new("ShaderNodeTexMagic")
    material.node_tree.links.new(noise.outputs["Fac"], bsdf.inputs["Alpha"])
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), 32, 32)
    notes = [w for w in exported.warnings if "'Grey'" in w]
    assert len(notes) == 1 and "Alpha" in notes[0] and exported.materials.arrays()["alpha"][1] == pytest.approx(0.25)


def test_smooth_shading_follows_the_true_sphere(tmp_path):
    """A smooth-shaded UV sphere lit from the camera side: with corner normals each pixel
    gets the radiance of the true sphere's normal, with facets it is off by the facet tilt."""
    scene = plane_under_light(watts=200.0, height=6.0)
    bpy.data.objects.remove(bpy.data.objects["Plane"])
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=24, ring_count=12, location=(0, 0, 0))
    sphere = bpy.context.active_object
    sphere.data.materials.append(bpy.data.materials["Grey"])
    scene.camera.data.ortho_scale = 2.2
    scene.render.resolution_x = scene.render.resolution_y = 64
    light = np.array([0.0, 0.0, 6.0])
    ys, xs = np.mgrid[0:64, 0:64]
    px = (xs + 0.5) / 64 * 2.2 - 1.1
    py = (ys + 0.5) / 64 * 2.2 - 1.1
    inside = px**2 + py**2 < 0.8**2  # away from the silhouette
    pz = np.sqrt(np.clip(1 - px**2 - py**2, 0, None))
    points = np.stack([px, py, pz], axis=-1)
    to_light = light - points
    d = np.linalg.norm(to_light, axis=-1)
    expected = 0.5 / math.pi * 200.0 / (4 * math.pi) * np.einsum("ijk,ijk->ij", points, to_light) / d**3

    def relative_error():
        pixels = render_to_pixels(scene, tmp_path)
        return np.median(np.abs(pixels[..., 0][inside] / expected[inside] - 1.0))

    flat_error = relative_error()
    blender_scenes.shade_smooth(sphere)
    smooth_error = relative_error()
    # Hit points still lie on the facets (about 1.5 % off in distance here), so the smooth
    # image is not exact, but the facet tilt no longer shows: 3x closer than flat shading.
    assert smooth_error < 0.02 and smooth_error < flat_error / 2.5, (smooth_error, flat_error)


def test_camera_window_follows_sensor_fit_and_shift():
    scene = plane_under_light()
    cam = scene.camera.data
    cam.type = "PERSP"
    cam.lens, cam.sensor_width, cam.sensor_fit = 50.0, 36.0, "AUTO"
    cam.shift_x = 0.1
    exported = export_camera(scene, 200, 100)
    x0, x1, y0, y1 = exported.window
    assert x1 - x0 == pytest.approx(36.0 / 50.0)  # horizontal fit: the sensor spans the width
    assert y1 - y0 == pytest.approx(18.0 / 50.0)
    assert (x0 + x1) / 2 == pytest.approx(0.1 * 36.0 / 50.0)  # shift is in units of the fitted size


def test_matches_cycles_on_a_lambert_plane_under_a_point_light(tmp_path):
    """Same scene through Tandem and Cycles (direct light only, no specular layer, black
    world, so both models are pure Lambert): the images agree."""
    scene = plane_under_light(watts=100.0, height=2.0, albedo=0.5)
    bsdf = next(n for n in bpy.data.materials["Grey"].node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    background = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
    background.inputs["Strength"].default_value = 0.0
    scene.tandem.samples = 16
    tandem = render_to_pixels(scene, tmp_path)

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 256
    scene.cycles.max_bounces = 0
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    cycles = render_to_pixels(scene, tmp_path)

    mean_t, mean_c = tandem[..., :3].mean(axis=(0, 1)), cycles[..., :3].mean(axis=(0, 1))
    assert np.allclose(mean_t, mean_c, rtol=0.02), f"channel means: Tandem {mean_t}, Cycles {mean_c}"
    # Per pixel, Cycles' 256-sample noise dominates; the median ratio is within 1 %.
    ratio = tandem[..., 0] / cycles[..., 0]
    assert abs(np.median(ratio) - 1.0) < 0.01
    assert np.percentile(np.abs(ratio - 1.0), 95) < 0.05
