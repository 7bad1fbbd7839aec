"""Rendered viewport shading, headless: what depsgraph updates mean, the export cache that
re-exports only what changed, the 3D view's camera from its matrices, the progressive
image, and the view_update / view_draw entry points up to the GPU (which needs a window)."""

import math
import sys
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import WORLD, plane_under_light, render_to_pixels  # noqa: E402
from mathutils import Matrix  # noqa: E402

import addon  # noqa: E402
from addon import viewport  # noqa: E402
from addon.export import ExportError  # noqa: E402
from addon.export.camera import export_camera  # noqa: E402
from addon.export.changes import classify_updates  # noqa: E402
from addon.export.viewport_camera import view_clip, viewport_camera, window_and_clip  # noqa: E402
from addon.viewport import ProgressiveBuffer, ViewportSession, viewport_settings  # noqa: E402
from tools import blender_scenes  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


class UpdateRecorder:
    """Runs a callback on the depsgraph updates of every edit, in a depsgraph_update_post
    handler: the only place (besides view_update) where `depsgraph.updates` is filled.
    Blender prints what a handler raises; the recorder raises it from `edit` instead."""

    def __init__(self, callback):
        self.callback = callback
        self.results = []
        self.errors = []
        bpy.app.handlers.depsgraph_update_post.append(self._handler)

    def _handler(self, _scene, depsgraph):
        try:
            self.results.append(self.callback(depsgraph, depsgraph.updates))
        except Exception as error:
            self.errors.append(error)

    def edit(self, change):
        """Applies `change`, evaluates, returns what the callback returned for it (the last
        batch's) or raises what it raised."""
        self.results.clear()
        self.errors.clear()
        change()
        bpy.context.view_layer.update()
        if self.errors:
            raise self.errors[-1]
        return self.results[-1] if self.results else None

    def close(self):
        bpy.app.handlers.depsgraph_update_post.remove(self._handler)


@pytest.fixture
def recorder():
    made = []

    def make(callback):
        made.append(UpdateRecorder(callback))
        return made[-1]

    yield make
    for r in made:
        r.close()


def bsdf_of(material):
    return next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")


def scene_with_cube():
    """plane_under_light plus a cube of its own material and a linked duplicate of it."""
    scene = plane_under_light()
    red = blender_scenes._principled("Red", (0.8, 0.1, 0.1))
    cube = blender_scenes._add_mesh_object("Cube", *_cube(0.5), red)
    cube.location = (0.0, 0.0, 0.5)
    twin = cube.copy()  # shares the cube's mesh
    twin.location = (2.0, 0.0, 0.5)
    scene.collection.objects.link(twin)
    twin.name = "Twin"
    return scene


def _cube(half):
    v = [(x, y, z) for x in (-half, half) for y in (-half, half) for z in (-half, half)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return v, faces


# -- change classification ----------------------------------------------------------------


def test_depsgraph_updates_map_to_the_reexports_they_need(recorder):
    scene = scene_with_cube()
    plane, light, cube = (bpy.data.objects[n] for n in ("Plane", "Light", "Cube"))
    rec = recorder(lambda _depsgraph, updates: classify_updates(updates))
    bpy.context.evaluated_depsgraph_get()

    moved = rec.edit(lambda: setattr(cube, "location", (0.5, 0.0, 0.5)))
    assert moved.reexports() == {"assembly"} and moved.transforms == {"Cube"} and not moved.geometry

    def edit_material():
        bsdf_of(bpy.data.materials["Grey"]).inputs["Base Color"].default_value = (0.2, 0.9, 0.2, 1.0)

    material = rec.edit(edit_material)
    assert material.reexports() == {"materials"} and material.materials == {"Grey"}

    assert rec.edit(lambda: setattr(light.data, "energy", 20.0)).reexports() == {"lights"}
    assert rec.edit(lambda: setattr(light, "location", (0.0, 1.0, 2.0))).reexports() == {"lights"}

    def edit_mesh():
        plane.data.vertices[0].co.z = 0.25
        plane.data.update()

    mesh = rec.edit(edit_mesh)
    assert mesh.reexports() == {"meshes", "assembly"} and mesh.geometry == {"Plane"}

    def edit_world():
        background = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
        background.inputs["Strength"].default_value = 2.0

    assert rec.edit(edit_world).reexports() == {"world"}
    assert rec.edit(lambda: setattr(scene.render, "film_transparent", True)).reexports() == {"scene"}
    # (Tandem's own settings may send no update at all when set from Python: the viewport
    # compares its settings on every draw, whatever the updates say.)
    # The scene camera's object: the viewport reads its view from the 3D view when it draws.
    assert rec.edit(lambda: setattr(scene.camera, "location", (0.0, 0.0, 11.0))).reexports() == set()

    hidden = rec.edit(lambda: cube.hide_set(True))
    assert hidden.reexports() == {"scene"}
    added = rec.edit(lambda: cube.modifiers.new("Subdivision", type="SUBSURF"))
    assert {"meshes", "assembly"} <= added.reexports() and "Cube" in added.geometry


def test_a_node_tree_edited_alone_refreshes_materials_and_world():
    def update(id_type, name, transform=False, geometry=False, shading=False):
        block = SimpleNamespace(id_type=id_type, name=name, name_full=name, type="MESH")
        return SimpleNamespace(
            id=block, is_updated_transform=transform, is_updated_geometry=geometry, is_updated_shading=shading
        )

    group = classify_updates([update("NODETREE", "Group")])
    assert group.all_materials and group.world and group.reexports() == {"materials", "world"}
    # Shading-only updates of mesh objects and meshes come with every material edit.
    edit = classify_updates(
        [update("OBJECT", "Plane", shading=True), update("MESH", "Plane", shading=True), update("MATERIAL", "Grey")]
    )
    assert edit.reexports() == {"materials"}
    # An empty moving may move the instances of a collection it instances.
    empty = classify_updates([update("OBJECT", "Empty", transform=True)])
    assert empty.reexports() == {"assembly"}
    assert classify_updates([]).reexports() == set()


# -- the export cache ---------------------------------------------------------------------


def session_recorder(recorder, session):
    rec = recorder(lambda depsgraph, updates: session.update(depsgraph, updates))
    session.update(bpy.context.evaluated_depsgraph_get())  # the first view_update: everything
    return rec


def counters(session):
    c = session.cache.counters
    return {
        "mesh_reads": c.mesh_reads,
        "assemblies": c.assemblies,
        "material_reads": c.material_reads,
        "light_exports": c.light_exports,
        "world_exports": c.world_exports,
        "scene_builds": session.scene_builds,
    }


def delta(before, after):
    return {key: after[key] - before[key] for key in before if after[key] != before[key]}


def test_transform_change_reuses_the_cached_meshes(recorder):
    scene_with_cube()
    session = ViewportSession()
    rec = session_recorder(recorder, session)
    first = counters(session)
    # Plane and cube read once each: the twin shares the cube's mesh.
    assert first["mesh_reads"] == 2 and first["scene_builds"] == 1
    assert session.cache.mesh.triangle_count == 2 + 12 + 12 and session.cache.mesh.unique_meshes == 2
    old_scene = session.native_scene

    cube = bpy.data.objects["Cube"]
    rec.edit(lambda: setattr(cube, "location", (0.0, 0.0, 3.0)))
    moved = counters(session)
    # The triangles moved, so the native scene is new, but no mesh was read again and
    # nothing else was re-exported.
    assert delta(first, moved) == {"assemblies": 1, "scene_builds": 1}
    assert session.native_scene is not old_scene
    assert session.cache.mesh.vertices[:, 2].max() == pytest.approx(3.5)

    # A linked duplicate moving: the same.
    rec.edit(lambda: setattr(bpy.data.objects["Twin"], "location", (-2.0, 0.0, 0.5)))
    assert delta(moved, counters(session)) == {"assemblies": 1, "scene_builds": 1}


def test_mesh_edit_rereads_that_mesh_only(recorder):
    scene_with_cube()
    session = ViewportSession()
    rec = session_recorder(recorder, session)
    before = counters(session)
    plane = bpy.data.objects["Plane"]

    def edit_mesh():
        plane.data.vertices[0].co.z = 0.25
        plane.data.update()

    rec.edit(edit_mesh)
    assert delta(before, counters(session)) == {"mesh_reads": 1, "assemblies": 1, "scene_builds": 1}
    assert np.isclose(session.cache.mesh.vertices[:, 2], 0.25).sum() == 1


def test_material_change_reexports_only_that_material(recorder):
    scene_with_cube()
    session = ViewportSession(preview_divider=0)
    rec = session_recorder(recorder, session)
    old_scene, version = session.native_scene, session.export_version
    before = counters(session)
    grey = bpy.data.materials["Grey"]
    index = session.cache.materials.names.index("Grey")
    triangle_material = session.cache.mesh.triangle_material.copy()

    rec.edit(lambda: setattr(bsdf_of(grey).inputs["Base Color"], "default_value", (0.1, 0.7, 0.2, 1.0)))
    assert delta(before, counters(session)) == {"material_reads": 1}
    # The native scene (and so its trees) is kept; the render restarts with the new colour.
    assert session.native_scene is old_scene and session.export_version == version + 1
    inputs = session.cache.job_inputs()
    assert np.allclose(inputs["base_colors"][index], (0.1, 0.7, 0.2))
    assert np.array_equal(inputs["triangle_material"], triangle_material)


def test_a_material_edit_shows_in_the_restarted_render(recorder):
    scene = scene_with_cube()
    scene.tandem.viewport_samples = 2
    session = ViewportSession(preview_divider=0)
    rec = session_recorder(recorder, session)
    camera = viewport_camera(camera_region_data(scene, 32, 32))
    session.sync(camera, 32, 32, viewport_settings(scene))
    session.finish()
    corner = session.buffer.image[2, 2, :3].copy()  # the grey plane, away from the cube
    assert corner[0] == pytest.approx(corner[1], rel=1e-4)
    grey = bpy.data.materials["Grey"]
    rec.edit(lambda: setattr(bsdf_of(grey).inputs["Base Color"], "default_value", (0.1, 0.7, 0.2, 1.0)))
    assert session.sync(camera, 32, 32, viewport_settings(scene)) == "started"
    session.finish()
    green = session.buffer.image[2, 2, :3]
    # Lambertian: the radiance scales with the albedo, channel by channel (0.5 before).
    assert green == pytest.approx(corner * np.array([0.1, 0.7, 0.2]) / 0.5, rel=1e-4)


def test_moving_a_collection_instancer_reassembles_its_instances_without_reading(recorder):
    scene = plane_under_light()
    red = blender_scenes._principled("Red", (0.8, 0.1, 0.1))
    collection = bpy.data.collections.new("Props")
    cube = bpy.data.objects.new("Cube", bpy.data.meshes.new("Cube"))
    cube.data.from_pydata(*_cube(0.5)[:1], [], _cube(0.5)[1])
    cube.data.materials.append(red)
    collection.objects.link(cube)
    empties = []
    for x in (-2.0, 2.0):
        empty = bpy.data.objects.new(f"Instancer{x:+.0f}", None)
        empty.instance_type = "COLLECTION"
        empty.instance_collection = collection
        empty.location = (x, 0.0, 0.5)
        scene.collection.objects.link(empty)
        empties.append(empty)
    session = ViewportSession()
    rec = session_recorder(recorder, session)
    before = counters(session)
    assert before["mesh_reads"] == 2 and session.cache.mesh.instances == 3  # plane + 2 instances of one cube
    rec.edit(lambda: setattr(empties[1], "location", (2.0, 0.0, 4.0)))
    assert delta(before, counters(session)) == {"assemblies": 1, "scene_builds": 1}
    assert session.cache.mesh.vertices[:, 2].max() == pytest.approx(4.5)


def test_a_texture_makes_only_its_objects_read_uvs_and_an_image_edit_rereads_no_mesh(recorder):
    scene_with_cube()
    plane = bpy.data.objects["Plane"]
    uv = plane.data.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32).reshape(-1))
    image = bpy.data.images.new("Checker", 2, 2, float_buffer=True)
    image.pixels.foreach_set(np.tile([0.2, 0.4, 0.6, 1.0], 4).astype(np.float32))
    session = ViewportSession(preview_divider=0)
    rec = session_recorder(recorder, session)
    assert session.cache.mesh.corner_uvs is None and "textures" not in session.cache.job_inputs()
    before, old_scene = counters(session), session.native_scene
    grey = bpy.data.materials["Grey"]

    def add_texture():
        tree = grey.node_tree
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        tree.links.new(node.outputs["Color"], bsdf_of(grey).inputs["Base Color"])

    rec.edit(add_texture)
    # The plane needs UVs now: its mesh alone is read again (the cubes' are not); the
    # triangles are the same, so the native scene and its trees stay.
    after = counters(session)
    assert {k: v for k, v in delta(before, after).items() if k not in ("light_exports", "world_exports")} == {
        "material_reads": 1,
        "mesh_reads": 1,
        "assemblies": 1,
    }
    assert session.native_scene is old_scene
    inputs = session.cache.job_inputs()
    assert inputs["corner_uvs"].shape == (3 * session.cache.mesh.triangle_count, 2)
    assert (
        len(inputs["textures"]) == 1 and inputs["base_color_texture"][session.cache.materials.names.index("Grey")] == 0
    )
    assert np.allclose(inputs["textures"][0]["pixels"], (0.2, 0.4, 0.6))
    camera = viewport_camera(camera_region_data(bpy.context.scene, 32, 32))
    session.sync(camera, 32, 32, viewport_settings(bpy.context.scene))
    session.finish()
    corner = session.buffer.image[2, 2, :3].copy()  # the plane, textured
    assert corner[2] > corner[1] > corner[0] > 0

    def paint():
        image.pixels.foreach_set(np.tile([0.6, 0.4, 0.2, 1.0], 4).astype(np.float32))
        image.update_tag()

    rec.edit(paint)
    painted = counters(session)
    assert painted["mesh_reads"] == after["mesh_reads"] and painted["scene_builds"] == after["scene_builds"]
    assert np.allclose(session.cache.job_inputs()["textures"][0]["pixels"], (0.6, 0.4, 0.2))
    session.sync(camera, 32, 32, viewport_settings(bpy.context.scene))
    session.finish()
    assert session.buffer.image[2, 2, :3] == pytest.approx(corner[::-1], rel=1e-4)


def _textured_plane_session(recorder, name, rgba):
    """The cube scene with UVs on its plane and a 2 x 2 Non-Color float image of colour
    `rgba` that no material reads yet: (session, recorder, image, the plane's material)."""
    scene_with_cube()
    plane = bpy.data.objects["Plane"]
    uv = plane.data.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32).reshape(-1))
    image = bpy.data.images.new(name, 2, 2, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    image.pixels.foreach_set(np.tile(rgba, 4).astype(np.float32))
    session = ViewportSession(preview_divider=0)
    return session, session_recorder(recorder, session), image, bpy.data.materials["Grey"]


def _assert_texture_added_reads_only_the_plane(session, rec, add):
    """The edit `add` (a texture on the plane's material): its mesh alone is read again,
    for its UVs (and tangents), as for a Base Color texture."""
    before = counters(session)
    rec.edit(add)
    assert {
        k: v for k, v in delta(before, counters(session)).items() if k not in ("light_exports", "world_exports")
    } == {
        "material_reads": 1,
        "mesh_reads": 1,
        "assemblies": 1,
    }


def _assert_painting_rereads_no_mesh(session, rec, image, rgba):
    """Painting the image reads the material and the image again, and no mesh."""
    before = counters(session)

    def paint():
        image.pixels.foreach_set(np.tile(rgba, 4).astype(np.float32))
        image.update_tag()

    rec.edit(paint)
    after = counters(session)
    assert after["mesh_reads"] == before["mesh_reads"] and after["material_reads"] > before["material_reads"]
    assert np.allclose(session.cache.job_inputs()["textures"][0]["pixels"], rgba[:3])


def test_an_image_on_roughness_is_read_again_when_painted(recorder):
    """A texture on a factor input reads UVs and is followed like the Base Color's: an
    edit of its image reads the material and the image again, and no mesh."""
    session, rec, image, grey = _textured_plane_session(recorder, "Rough", [0.3, 0.3, 0.3, 1.0])

    def add_texture():
        node = grey.node_tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        grey.node_tree.links.new(node.outputs["Color"], bsdf_of(grey).inputs["Roughness"])

    _assert_texture_added_reads_only_the_plane(session, rec, add_texture)
    inputs = session.cache.job_inputs()
    index = session.cache.materials.names.index("Grey")
    assert inputs["factor_textures"]["roughness"][index] == 0 and inputs["base_color_texture"][index] == -1
    assert inputs["corner_uvs"].shape == (3 * session.cache.mesh.triangle_count, 2)
    _assert_painting_rereads_no_mesh(session, rec, image, [0.7, 0.7, 0.7, 1.0])


def test_an_image_behind_colour_nodes_is_followed(recorder):
    """An image on the Roughness through an Invert and a reroute: its ops reach the job,
    and painting the image reads the material and the image again, no mesh."""
    session, rec, image, grey = _textured_plane_session(recorder, "Gloss", [0.3, 0.3, 0.3, 1.0])

    def add_texture():
        tree = grey.node_tree
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        invert = tree.nodes.new("ShaderNodeInvert")
        reroute = tree.nodes.new("NodeReroute")
        tree.links.new(node.outputs["Color"], invert.inputs["Color"])
        tree.links.new(invert.outputs["Color"], reroute.inputs[0])
        tree.links.new(reroute.outputs[0], bsdf_of(grey).inputs["Roughness"])

    _assert_texture_added_reads_only_the_plane(session, rec, add_texture)
    inputs = session.cache.job_inputs()
    assert inputs["factor_textures"]["roughness"][session.cache.materials.names.index("Grey")] == 0
    (invert_step,) = inputs["textures"][0]["ops"]
    np.testing.assert_allclose(invert_step["matrix"], -np.eye(3))
    np.testing.assert_allclose(invert_step["offset"], np.ones(3))
    _assert_painting_rereads_no_mesh(session, rec, image, [0.7, 0.7, 0.7, 1.0])


def test_a_normal_map_reads_tangents_and_its_image_is_followed(recorder):
    """A Normal Map node on the Normal input: the plane's mesh alone is read again (for its
    UVs and tangents), and painting the map's image reads the material again, no mesh."""
    session, rec, image, grey = _textured_plane_session(recorder, "Bumps", [0.5, 0.5, 1.0, 1.0])

    def add_normal_map():
        tree = grey.node_tree
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        normal_map = tree.nodes.new("ShaderNodeNormalMap")
        tree.links.new(node.outputs["Color"], normal_map.inputs["Color"])
        tree.links.new(normal_map.outputs["Normal"], bsdf_of(grey).inputs["Normal"])

    _assert_texture_added_reads_only_the_plane(session, rec, add_normal_map)
    inputs = session.cache.job_inputs()
    assert inputs["normal_map"]["texture"][session.cache.materials.names.index("Grey")] == 0
    assert inputs["corner_tangents"].shape == (3 * session.cache.mesh.triangle_count, 6)
    _assert_painting_rereads_no_mesh(session, rec, image, [0.7, 0.5, 0.9, 1.0])


def test_a_bump_s_height_image_is_followed(recorder):
    """A Bump node whose Height reads an image: the job gets the bump, and painting the
    image reads the material again, no mesh."""
    session, rec, image, grey = _textured_plane_session(recorder, "Heights", [0.5, 0.5, 0.5, 1.0])

    def add_bump():
        tree = grey.node_tree
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        bump = tree.nodes.new("ShaderNodeBump")
        tree.links.new(node.outputs["Color"], bump.inputs["Height"])
        tree.links.new(bump.outputs["Normal"], bsdf_of(grey).inputs["Normal"])

    _assert_texture_added_reads_only_the_plane(session, rec, add_bump)
    inputs = session.cache.job_inputs()
    assert inputs["bump"]["texture"][session.cache.materials.names.index("Grey")] == 0
    _assert_painting_rereads_no_mesh(session, rec, image, [0.7, 0.7, 0.7, 1.0])


def test_light_and_world_changes_reexport_only_themselves(recorder):
    scene = scene_with_cube()
    session = ViewportSession()
    rec = session_recorder(recorder, session)
    old_scene = session.native_scene
    before = counters(session)
    light = bpy.data.objects["Light"]

    rec.edit(lambda: setattr(light.data, "energy", 25.0))
    after_light = counters(session)
    assert delta(before, after_light) == {"light_exports": 1}
    # 25 W: intensity 25 / (4 pi) W/sr.
    assert session.cache.lights.colors[0] == pytest.approx(np.full(3, 25.0 / (4 * math.pi)))

    def edit_world():
        background = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
        background.inputs["Strength"].default_value = 2.0

    rec.edit(edit_world)
    assert delta(after_light, counters(session)) == {"world_exports": 1}
    assert session.cache.world_color == pytest.approx(2.0 * np.array(WORLD))
    assert session.native_scene is old_scene


def test_a_shadow_terminator_offset_edit_reassembles_without_rereading(recorder):
    """The Geometry Offset goes with each smooth triangle: an object's edit (which Blender
    sends with no flag set) reassembles from the cached meshes, on the same native scene."""
    scene_with_cube()
    cube = bpy.data.objects["Cube"]
    blender_scenes.shade_smooth(cube)  # the twin shares its mesh
    session = ViewportSession()
    rec = session_recorder(recorder, session)
    before = counters(session)
    assert np.allclose(np.unique(session.cache.mesh.terminator_offset), [0.0, 0.1])  # the flat plane, the cubes
    rec.edit(lambda: setattr(cube, "shadow_terminator_geometry_offset", 0.5))
    after = counters(session)
    assert after["mesh_reads"] == before["mesh_reads"] and after["assemblies"] == before["assemblies"] + 1
    assert after["scene_builds"] == before["scene_builds"]
    assert np.allclose(np.unique(session.cache.mesh.terminator_offset), [0.0, 0.1, 0.5])


def test_hiding_and_showing_an_object_reassembles_without_rereading(recorder):
    scene_with_cube()
    session = ViewportSession()
    rec = session_recorder(recorder, session)
    before = counters(session)
    version = session.export_version
    cube = bpy.data.objects["Cube"]

    rec.edit(lambda: cube.hide_set(True))
    hidden = counters(session)
    assert session.cache.mesh.triangle_count == 2 + 12
    assert hidden["mesh_reads"] == before["mesh_reads"] and hidden["assemblies"] == before["assemblies"] + 1
    # A settings change sends a Scene update too; with nothing else changed nothing is redone.
    rec.edit(lambda: setattr(bpy.context.scene.render, "film_transparent", True))
    assert delta(hidden, counters(session)) == {"light_exports": 1, "world_exports": 1}  # compared, unchanged
    assert session.export_version == version + 1

    rec.edit(lambda: cube.hide_set(False))
    assert session.cache.mesh.triangle_count == 2 + 12 + 12


def test_nothing_left_to_render_is_an_error_and_the_next_update_starts_over(recorder):
    scene_with_cube()
    session = ViewportSession()
    rec = session_recorder(recorder, session)

    def remove_meshes():
        for name in ("Plane", "Cube", "Twin"):
            bpy.data.objects.remove(bpy.data.objects[name])

    with pytest.raises(ExportError, match="nothing to render"):
        rec.edit(remove_meshes)
    assert session.native_scene is None and not session.cache.ready
    rec.edit(lambda: bpy.ops.mesh.primitive_cube_add(size=1.0))
    assert session.cache.ready and session.cache.mesh.triangle_count == 12


# -- the viewport camera ------------------------------------------------------------------


def camera_region_data(scene, width, height):
    """A RegionView3D-like view through the scene camera: its matrices as Blender builds them."""
    camera = scene.camera
    depsgraph = bpy.context.evaluated_depsgraph_get()
    render = scene.render
    window = camera.calc_matrix_camera(
        depsgraph, x=width, y=height, scale_x=render.pixel_aspect_x, scale_y=render.pixel_aspect_y
    )
    view = camera.matrix_world.normalized().inverted()
    return region_data(view, window, view_perspective="CAMERA")


def region_data(view, window, view_perspective="PERSP"):
    return SimpleNamespace(
        view_matrix=view,
        window_matrix=window,
        perspective_matrix=window @ view,
        is_perspective=abs(window[3][3]) < 0.5,
        view_perspective=view_perspective,
        view_camera_zoom=0.0,
        view_camera_offset=(0.0, 0.0),
    )


def assert_same_camera(a, b, far_rel=1e-6):
    for name in ("position", "right", "up", "back"):
        assert np.allclose(getattr(a, name), getattr(b, name), atol=2e-6), name
    assert np.allclose(a.window, b.window, rtol=1e-5, atol=1e-6)
    assert a.orthographic == b.orthographic
    assert a.clip_start == pytest.approx(b.clip_start, rel=1e-5)
    assert a.clip_end == pytest.approx(b.clip_end, rel=far_rel)


@pytest.mark.parametrize("kind", ["PERSP", "ORTHO"])
def test_viewport_camera_through_the_scene_camera_is_the_final_render_camera(kind):
    scene = plane_under_light()
    camera = scene.camera
    camera.matrix_world = blender_scenes.look_at_matrix((3.0, -4.0, 6.0), (0.0, 0.5, 0.0), (0.0, 0.0, 1.0))
    cam = camera.data
    cam.type = kind
    cam.lens, cam.sensor_width, cam.sensor_fit = 35.0, 32.0, "AUTO"
    cam.ortho_scale = 7.5
    cam.shift_x, cam.shift_y = 0.12, -0.05
    cam.clip_start, cam.clip_end = 0.3, 80.0
    for width, height in ((320, 180), (150, 240)):
        final = export_camera(scene, width, height)
        view = camera_region_data(scene, width, height)
        # In camera view the clip range is the camera's; from the matrix alone, a float32
        # perspective projection gives the far end to about 1e-4 here.
        clip = view_clip(view, None, scene)
        assert_same_camera(viewport_camera(view, clip), final)
        assert_same_camera(viewport_camera(view), final, far_rel=1e-6 if kind == "ORTHO" else 1e-3)


def perspective_m4(left, right, bottom, top, near, far):
    """Blender's perspective_m4, as mathutils rows."""
    return Matrix(
        (
            (2 * near / (right - left), 0, (right + left) / (right - left), 0),
            (0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0),
            (0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)),
            (0, 0, -1, 0),
        )
    )


def orthographic_m4(left, right, bottom, top, near, far):
    return Matrix(
        (
            (2 / (right - left), 0, 0, -(right + left) / (right - left)),
            (0, 2 / (top - bottom), 0, -(top + bottom) / (top - bottom)),
            (0, 0, -2 / (far - near), -(far + near) / (far - near)),
            (0, 0, 0, 1),
        )
    )


def test_user_views_read_back_their_window_and_clip_range():
    to_world = blender_scenes.look_at_matrix((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    view = to_world.inverted()
    # A perspective user view: the window at distance 1 is the near-plane window / near.
    persp = perspective_m4(-0.02, 0.03, -0.01, 0.015, 0.01, 1000.0)
    window, clip = window_and_clip(np.array(persp, np.float64))
    assert np.allclose(window, (-2.0, 3.0, -1.0, 1.5), rtol=1e-5)
    assert clip[0] == pytest.approx(0.01, rel=1e-5) and clip[1] == pytest.approx(1000.0, rel=5e-3)
    space = SimpleNamespace(clip_start=0.01, clip_end=1000.0)
    camera = viewport_camera(region_data(view, persp), view_clip(region_data(view, persp), space, None))
    assert camera.clip_start == pytest.approx(0.01) and camera.clip_end == pytest.approx(1000.0)
    assert not camera.orthographic and np.allclose(camera.position, (1.0, 2.0, 3.0), atol=1e-5)
    assert np.allclose(camera.back, np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0), atol=1e-6)
    # An orthographic user view clips from behind the view point (Blender: -clip_end / 2):
    # the rays start that far back instead, at t = 0, and keep their far end.
    ortho = orthographic_m4(-4.0, 4.0, -2.5, 2.5, -50.0, 100.0)
    camera = viewport_camera(region_data(view, ortho, "ORTHO"))
    assert camera.orthographic and np.allclose(camera.window, (-4.0, 4.0, -2.5, 2.5), rtol=1e-5)
    assert camera.clip_start == 0.0 and camera.clip_end == pytest.approx(150.0, rel=1e-5)
    assert np.allclose(camera.position, np.array([1.0, 2.0, 3.0]) + 50.0 * camera.back, atol=1e-4)
    with pytest.raises(ExportError, match="not a finite"):
        viewport_camera(region_data(view, Matrix.Diagonal((1.0, 1.0, float("nan"), 1.0))))


def test_viewport_render_through_the_camera_matches_the_final_render(tmp_path):
    scene = scene_with_cube()
    scene.render.resolution_x, scene.render.resolution_y = 96, 64
    scene.camera.matrix_world = blender_scenes.look_at_matrix((4.0, -6.0, 5.0), (0.0, 0.0, 0.3), (0.0, 0.0, 1.0))
    scene.camera.data.type = "PERSP"
    scene.tandem.samples = scene.tandem.viewport_samples = 4
    final = render_to_pixels(scene, tmp_path)

    session = ViewportSession()  # with its preview: 96 x 64 is large enough
    session.update(bpy.context.evaluated_depsgraph_get())
    view = camera_region_data(scene, 96, 64)
    camera = viewport_camera(view, view_clip(view, None, scene))
    assert session.sync(camera, 96, 64, viewport_settings(scene)) == "started"
    assert session.stage == "preview"
    session.finish()
    assert session.stage == "final" and session.restarts == 2
    assert session.buffer.samples == 4 and session.buffer.complete
    image = session.buffer.image
    # The same rays up to the float rounding of the camera read back from its matrices
    # (positions within 1e-6): no pixel lands on another surface.
    assert np.abs(image - final).max() < 1e-4
    assert np.abs(image - final).mean() < 1e-6


# -- restarts: camera, settings, deferral -------------------------------------------------


def test_camera_change_restarts_the_render_without_any_reexport():
    scene = scene_with_cube()
    scene.tandem.viewport_samples = 2
    session = ViewportSession(preview_divider=0)
    session.update(bpy.context.evaluated_depsgraph_get())
    settings = viewport_settings(scene)
    session.sync(viewport_camera(camera_region_data(scene, 40, 30)), 40, 30, settings)
    session.finish()
    assert session.buffer.samples == 2
    before, native_scene, restarts = counters(session), session.native_scene, session.restarts
    finished_image = session.buffer.image.copy()

    # Nothing changed: the finished render stays.
    assert session.sync(viewport_camera(camera_region_data(scene, 40, 30)), 40, 30, settings) == "running"
    scene.camera.location.x += 0.5
    moved = viewport_camera(camera_region_data(scene, 40, 30))
    assert session.sync(moved, 40, 30, settings) == "started"
    # The restart clears the image; nothing was exported again and the native scene is kept.
    assert session.buffer.samples == 0 and not session.buffer.image.any()
    assert counters(session) == before and session.native_scene is native_scene
    assert session.restarts == restarts + 1 and session.camera is moved
    # The new job renders on the same native scene: its tree is there before it starts.
    assert session.job.stats()["trees"]["bvh"]["built"]
    session.finish()
    assert session.buffer.samples == 2 and not np.array_equal(session.buffer.image, finished_image)

    # A render setting restarts it too, on the same scene; so does a new size.
    scene.tandem.max_depth = 0
    assert session.sync(moved, 40, 30, viewport_settings(scene)) == "started"
    assert session.sync(moved, 50, 30, viewport_settings(scene)) in ("started", "deferred")
    session.stop()
    assert counters(session) == before and session.native_scene is native_scene


def test_a_restart_on_the_same_scene_waits_for_the_first_pass_that_builds_the_trees():
    scene = scene_with_cube()
    scene.tandem.viewport_samples = 1 << 12
    session = ViewportSession(preview_divider=0)
    session.update(bpy.context.evaluated_depsgraph_get())
    settings = viewport_settings(scene)
    camera = viewport_camera(camera_region_data(scene, 1024, 1024))
    session.sync(camera, 1024, 1024, settings)
    scene.camera.location.x += 0.5
    moved = viewport_camera(camera_region_data(scene, 1024, 1024))
    # 2 samples of a megapixel take far longer than this call: the first pass is not done.
    assert session.sync(moved, 1024, 1024, settings) == "deferred"
    assert session.camera is camera and session.restarts == 1
    for _ in range(2000):
        session.poll()
        if session.restarts == 2:
            break
        viewport.time.sleep(0.01)
    assert session.restarts == 2 and session.camera is moved
    assert session.job.stats()["trees"]["bvh"]["built"]
    # Now a pass of this export and these settings is done: the trees are there, and the
    # next view starts at once, mid-pass.
    scene.camera.location.x += 0.5
    third = viewport_camera(camera_region_data(scene, 1024, 1024))
    assert session.sync(third, 1024, 1024, settings) == "started" and session.camera is third
    assert not session.job.stats()["passes"]
    # A new setting may need other trees (AO: the BSP with the coupled strategy): it waits again.
    scene.tandem.ao_samples = 1
    assert session.sync(third, 1024, 1024, viewport_settings(scene)) == "deferred"
    session.stop()


# -- the progressive image ----------------------------------------------------------------


def test_progressive_buffer_assembles_tiles_and_restart_clears_it():
    buffer = ProgressiveBuffer(6, 4)
    assert buffer.samples == 0 and not buffer.complete and not buffer.showable
    left = np.full((4, 3, 4), 0.25, np.float32)
    right = np.full((4, 3, 4), 0.75, np.float32)
    version = buffer.version
    assert buffer.add_tiles([(0, 0, 3, 4, left, 2)]) == 1
    assert buffer.version != version and buffer.showable
    assert buffer.samples == 0 and not buffer.complete  # the right half has nothing yet
    buffer.add_tiles([(3, 0, 3, 4, right, 2)])
    assert buffer.samples == 2 and buffer.complete
    buffer.add_tiles([(0, 0, 3, 4, left * 2, 4)])  # the next pass reaches the left half first
    assert buffer.samples == 2
    assert np.array_equal(buffer.image[:, :3], left * 2) and np.array_equal(buffer.image[:, 3:], right)
    assert buffer.pixels().shape == (6 * 4 * 4,) and buffer.pixels().dtype == np.float32

    buffer.restart(6, 4)
    assert buffer.samples == 0 and not buffer.image.any() and not buffer.showable
    # A base image (a preview) fills the image, scaled up, until tiles replace it.
    preview = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    buffer.restart(6, 4, base=preview)
    assert buffer.showable and buffer.samples == 0
    assert np.array_equal(buffer.image[::2, ::2], preview) and np.array_equal(buffer.image[1::2, 1::2], preview)


def test_progressive_buffer_follows_the_passes_of_a_real_job():
    scene = scene_with_cube()
    scene.tandem.viewport_samples = 8
    scene.tandem.tile_size = 16
    session = ViewportSession(preview_divider=0)
    session.update(bpy.context.evaluated_depsgraph_get())
    session.sync(viewport_camera(camera_region_data(scene, 48, 40)), 48, 40, viewport_settings(scene))
    seen = set()
    while session.poll():
        seen.add(session.buffer.samples)
        viewport.time.sleep(0.001)
    seen.add(session.buffer.samples)
    assert seen <= {0, 2, 4, 8} and 8 in seen
    stats = session.job.stats()
    assert [p["samples"] for p in stats["passes"]] == [2, 4, 8]
    assert session.buffer.tiles_received == 3 * 3 * 3  # 3 x 3 tiles, each pass
    assert np.isfinite(session.buffer.image).all() and session.buffer.image[..., 3].min() == 1.0
    assert "8/8 spp" in session.status() and "done" in session.status()


# -- the RenderEngine entry points, up to the GPU -----------------------------------------


class FakeEngine:
    """What view_update and view_draw use of a RenderEngine, recorded."""

    def __init__(self):
        self.reports, self.stats, self.redraws = [], [], 0

    def report(self, level, message):
        self.reports.append((level, message))

    def update_stats(self, stats, info):
        self.stats.append(info)

    def tag_redraw(self):
        self.redraws += 1

    def get_preview_pixel_size(self, _scene):
        return 2


class RecordingDisplay:
    def __init__(self):
        self.draws = []

    def draw(self, engine, scene, session, width, height):
        self.draws.append((session.buffer.version, width, height))


def draw_until_done(engine, context, depsgraph, limit=2000):
    """view_draw until a draw asks for no further redraw (the render is done)."""
    for _ in range(limit):
        redraws = engine.redraws
        viewport.view_draw(engine, context, depsgraph)
        if engine.redraws == redraws:
            return
        viewport.time.sleep(0.002)
    raise AssertionError("the viewport render never finished")


def test_view_update_and_view_draw_render_and_an_export_error_draws_nothing(recorder):
    scene = scene_with_cube()
    scene.tandem.viewport_samples = 2
    engine = FakeEngine()
    session = viewport.session_of(engine)
    session.preview_divider = 0
    display = engine._tandem_display = RecordingDisplay()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    context = SimpleNamespace(
        region=SimpleNamespace(width=60, height=41), region_data=camera_region_data(scene, 60, 41)
    )
    rec = recorder(lambda depsgraph, _updates: viewport.view_update(engine, context, depsgraph))

    viewport.view_update(engine, context, depsgraph)
    assert session.error is None and not engine.reports and engine.redraws == 1
    draw_until_done(engine, context, depsgraph)
    # Preview pixel size 2: the render is half the region, drawn over all of it.
    assert session.size == (30, 21) and display.draws[-1][1:] == (60, 41)
    assert session.buffer.samples == 2 and "2/2 spp" in engine.stats[-1]
    assert display.draws[-1][0] == session.buffer.version, "the last draw shows the finished image"

    def remove_meshes():
        for name in ("Plane", "Cube", "Twin"):
            bpy.data.objects.remove(bpy.data.objects[name])

    draws = len(display.draws)
    rec.edit(remove_meshes)  # view_update in the handler: the error stays inside it
    assert session.error and "nothing to render" in session.error
    assert engine.reports == [({"ERROR"}, session.error)] and engine.stats[-1] == session.error
    assert session.job is None
    viewport.view_draw(engine, context, depsgraph)
    assert len(display.draws) == draws, "an export error draws nothing"
    rec.edit(lambda: setattr(bpy.data.objects["Light"], "location", (0.0, 0.0, 3.0)))
    assert len(engine.reports) == 1, "the same error is reported once"

    rec.edit(lambda: bpy.ops.mesh.primitive_cube_add(size=1.0))
    assert session.error is None and session.cache.mesh.triangle_count == 12
    draw_until_done(engine, context, depsgraph)
    assert len(display.draws) > draws and session.buffer.samples == 2


def test_a_bad_view_is_reported_and_retried_on_the_next_draw():
    scene = scene_with_cube()
    engine = FakeEngine()
    session = viewport.session_of(engine)
    display = engine._tandem_display = RecordingDisplay()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    viewport.view_update(engine, None, depsgraph)
    flat = Matrix.Diagonal((1.0, 1.0, 0.0, 1.0))  # a singular view matrix
    bad = SimpleNamespace(region=SimpleNamespace(width=32, height=32), region_data=region_data(flat, flat))
    viewport.view_draw(engine, bad, depsgraph)
    assert not display.draws and engine.reports and "3D view" in engine.reports[0][1]
    good = SimpleNamespace(region=bad.region, region_data=camera_region_data(scene, 32, 32))
    viewport.view_draw(engine, good, depsgraph)
    assert len(display.draws) == 1 and session.job is not None
    session.stop()


class FakeTexture:
    def __init__(self, size, format, data):  # gpu.types.GPUTexture's keywords
        self.size, self.format, self.data = size, format, data


def test_display_uploads_each_new_image_once_and_draws_it_over_the_region(monkeypatch):
    """The GPU part with a stand-in gpu module (background Blender has no GPU context):
    what Display calls, in which order; and that the real module has those calls."""
    import inspect

    import gpu
    from gpu_extras import presets

    assert hasattr(gpu.types, "GPUTexture") and hasattr(gpu.types, "Buffer") and hasattr(gpu.state, "blend_set")
    assert "RGBA16F" in gpu.types.GPUTexture.__doc__
    assert list(inspect.signature(presets.draw_texture_2d).parameters)[:4] == ["texture", "position", "width", "height"]

    calls = []
    fake_gpu = SimpleNamespace(
        types=SimpleNamespace(Buffer=lambda fmt, n, data: (fmt, n, data), GPUTexture=FakeTexture),
        state=SimpleNamespace(blend_set=lambda mode: calls.append(("blend", mode))),
    )
    fake_presets = SimpleNamespace(draw_texture_2d=lambda *args: calls.append(("draw", *args)))
    monkeypatch.setitem(sys.modules, "gpu", fake_gpu)
    monkeypatch.setitem(sys.modules, "gpu_extras.presets", fake_presets)
    engine = SimpleNamespace(
        bind_display_space_shader=lambda scene: calls.append(("bind", scene)),
        unbind_display_space_shader=lambda: calls.append(("unbind",)),
    )
    session = SimpleNamespace(buffer=ProgressiveBuffer(4, 2))
    display = viewport.Display()

    display.draw(engine, "scene", session, 8, 4)
    assert calls == [] and display.texture is None, "nothing to draw before the first image"
    session.buffer.add_tiles([(0, 0, 4, 2, np.full((2, 4, 4), 0.5, np.float32), 2)])
    display.draw(engine, "scene", session, 8, 4)
    texture = display.texture
    assert texture.size == (4, 2) and texture.format == "RGBA16F"
    fmt, count, data = texture.data
    assert fmt == "FLOAT" and count == 32 and data.dtype == np.float32 and np.all(data == 0.5)
    assert calls == [
        ("blend", "ALPHA_PREMULT"),
        ("bind", "scene"),
        ("draw", texture, (0, 0), 8, 4),
        ("unbind",),
        ("blend", "NONE"),
    ]
    display.draw(engine, "scene", session, 8, 4)
    assert display.texture is texture, "an unchanged image is not uploaded again"
    # A restart keeps the last image on screen until the new render has something to show.
    session.buffer.restart(4, 2)
    display.draw(engine, "scene", session, 8, 4)
    assert display.texture is texture
    session.buffer.add_tiles([(0, 0, 2, 2, np.ones((2, 2, 4), np.float32), 1)])
    display.draw(engine, "scene", session, 8, 4)
    assert display.texture is not texture
