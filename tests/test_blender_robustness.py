"""Blender-side bad input, in headless Blender (the bpy module): an empty scene, no camera,
zero-scale and NaN transforms, meshes without faces, a 10M-triangle scene, cancelling
mid-render, 20 renders in a row and an opened .blend. Each case ends in a correct render or
a clear ERROR report, Blender keeps rendering afterwards, and the user's .blend is untouched.

Reports are read from session.LAST_REPORTS: headless Blender raises RuntimeError for an
ERROR report and only prints warnings."""

import hashlib
import math
import resource
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import plane_under_light, render_to_pixels  # noqa: E402

import addon  # noqa: E402
from addon import session  # noqa: E402
from tools import blender_scenes  # noqa: E402

WATTS, LIGHT_HEIGHT, ALBEDO = 100.0, 2.0, 0.5
# Cycles' radiance of the plane straight below the light: albedo / pi * P / (4 pi) / h^2.
PLANE_CENTRE_RADIANCE = ALBEDO / math.pi * WATTS / (4 * math.pi) / LIGHT_HEIGHT**2


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


def render_error():
    """Renders, expecting an ERROR report: Blender's RuntimeError message."""
    with pytest.raises(RuntimeError) as failure:
        bpy.ops.render.render(write_still=False)
    return str(failure.value)


def reports(level):
    return [message for kind, message in session.LAST_REPORTS if kind == level]


def assert_blender_still_renders(tmp_path):
    """After a failed render, the same process renders a good scene correctly."""
    pixels = render_to_pixels(plane_under_light(), tmp_path / "after.exr")
    assert np.allclose(pixels[15:17, 15:17, :3], PLANE_CENTRE_RADIANCE, rtol=0.01)
    assert not reports("ERROR")


def assert_plane_rendered(pixels):
    """The plane under the light, as without the bad object: finite, lit as Cycles lights it."""
    assert np.isfinite(pixels).all()
    assert np.allclose(pixels[15:17, 15:17, :3], PLANE_CENTRE_RADIANCE, rtol=0.01)
    assert np.all(pixels[..., 3] == 1.0)


def add_cube(name, location=(0, 0, 1), size=0.5):
    bpy.ops.mesh.primitive_cube_add(size=size, location=location)
    cube = bpy.context.active_object
    cube.name = name
    return cube


# 1. An empty scene.


def test_scene_without_any_object_is_refused_with_a_clear_error(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.engine = "TANDEM"
    # Blender checks the camera before it calls any engine, so this is Blender's message.
    assert "no camera" in render_error()
    assert_blender_still_renders(tmp_path)


@pytest.mark.parametrize("emptied", ["objects removed", "plane hidden from render"])
def test_scene_with_nothing_to_render_reports_an_error(tmp_path, emptied):
    scene = plane_under_light()
    plane = bpy.data.objects["Plane"]
    if emptied == "objects removed":
        bpy.data.objects.remove(plane)
    else:
        plane.hide_render = True
    message = render_error()
    assert "Tandem: nothing to render: the scene has no visible mesh geometry" in message
    assert reports("ERROR") == [message.removeprefix("Error: ").strip()]
    assert session.LAST_STATS == {}, "a failed render leaves no statistics behind"
    assert scene.camera is not None
    assert_blender_still_renders(tmp_path)


# 2. No camera.


def test_scene_without_camera_is_refused_with_a_clear_error(tmp_path):
    scene = plane_under_light()
    scene.camera = None
    assert "no camera" in render_error()
    assert_blender_still_renders(tmp_path)


@pytest.mark.parametrize("broken", ["zero scale", "NaN location"])
def test_camera_with_a_degenerate_transform_reports_an_error(tmp_path, broken):
    scene = plane_under_light()
    if broken == "zero scale":
        scene.camera.scale = (0.0, 0.0, 0.0)
    else:
        scene.camera.location = (math.nan, 0.0, 0.0)
    message = render_error()
    assert "Tandem: camera 'Camera' has a degenerate transform" in message
    assert reports("ERROR") and "degenerate transform" in reports("ERROR")[0]
    assert_blender_still_renders(tmp_path)


# 3. Zero scale and NaN transforms.


def test_zero_scale_object_beside_a_normal_one_renders_without_nan(tmp_path):
    plane_under_light()
    cube = add_cube("Flat Cube")
    cube.scale = (0.0, 0.0, 0.0)  # every triangle collapses to a point
    squashed = add_cube("Squashed Cube", location=(0.5, 0.5, 1.0))
    squashed.scale = (1.0, 1.0, 0.0)  # a singular matrix: no inverse for its normals
    squashed.hide_render = True  # in the export only below
    pixels = render_to_pixels(bpy.context.scene, tmp_path / "zero.exr")
    # Between the light and the plane, but with no area: no shadow, no NaN, no warning.
    assert_plane_rendered(pixels)
    assert session.LAST_STATS["triangles"] == 2 + 12
    assert not reports("WARNING") and not reports("ERROR")

    squashed.hide_render = False  # a flat but visible square: its shadow misses the plane's centre
    pixels = render_to_pixels(bpy.context.scene, tmp_path / "squashed.exr")
    assert_plane_rendered(pixels)
    assert session.LAST_STATS["triangles"] == 2 + 12 + 12


def _nan_location(obj):
    obj.location = (math.nan, 0.0, 0.0)


def _nan_rotation(obj):
    # (A NaN written into matrix_world's rotation part does not stay: Blender decomposes
    # the matrix into a zero scale, which the zero-scale case covers.)
    obj.rotation_euler = (0.0, math.nan, 0.0)


def _nan_matrix_translation(obj):
    matrix = obj.matrix_world.copy()
    matrix[2][3] = math.nan
    obj.matrix_world = matrix


def _infinite_location(obj):
    obj.location = (math.inf, 0.0, 0.0)  # Blender stores 3.4e38: beyond the core's 1e30


@pytest.mark.parametrize("break_transform", [_nan_location, _nan_rotation, _nan_matrix_translation, _infinite_location])
def test_object_with_a_non_finite_transform_is_left_out_with_a_warning(tmp_path, break_transform):
    plane_under_light()
    broken = add_cube("Broken Cube")
    break_transform(broken)
    pixels = render_to_pixels(bpy.context.scene, tmp_path / "nan.exr")
    assert_plane_rendered(pixels)
    assert session.LAST_STATS["triangles"] == 2 and session.LAST_STATS["instances"] == 1
    (warning,) = reports("WARNING")
    assert "left out 1 object with a NaN or infinite transform" in warning and "'Broken Cube'" in warning
    assert not reports("ERROR")


def test_each_left_out_object_is_counted_and_named(tmp_path):
    plane_under_light()
    broken = add_cube("Broken Cube")
    broken.location = (math.nan, 0.0, 0.0)
    for k in range(2):  # linked duplicates: the same mesh, each with its own broken transform
        twin = broken.copy()
        twin.name = f"Broken Twin {k}"
        bpy.context.scene.collection.objects.link(twin)
    light = bpy.data.objects["Light"].copy()  # a second light, with a NaN position
    light.name = "Broken Light"
    light.location = (0.0, math.nan, 1.0)
    bpy.context.scene.collection.objects.link(light)
    pixels = render_to_pixels(bpy.context.scene, tmp_path / "nan.exr")
    assert_plane_rendered(pixels)  # lit by the one good light only
    assert session.LAST_STATS["lights"] == 1
    objects, lights = sorted(reports("WARNING"))
    assert objects.startswith("Tandem: left out 3 objects with a NaN or infinite transform")
    assert all(f"'{name}'" in objects for name in ("Broken Cube", "Broken Twin 0", "Broken Twin 1"))
    assert "left out lights with a NaN or infinite position" in lights and "'Broken Light'" in lights


def test_scene_of_only_non_finite_objects_reports_an_error_naming_them(tmp_path):
    plane_under_light()
    bpy.data.objects["Plane"].location = (math.nan, 0.0, 0.0)
    message = render_error()
    assert "nothing to render" in message and "'Plane' left out for a NaN or infinite transform" in message
    assert_blender_still_renders(tmp_path)


# 4. Meshes without faces.


def add_faceless_meshes():
    material = bpy.data.materials["Grey"]
    blender_scenes._add_mesh_object("Points", [(0, 0, 1), (1, 0, 1), (0, 1, 1)], [], material)
    mesh = bpy.data.meshes.new("Wire")
    mesh.from_pydata([(0, 0, 1.5), (1, 1, 1.5), (1, 0, 1.5)], [(0, 1), (1, 2)], [])
    wire = bpy.data.objects.new("Wire", mesh)
    bpy.context.scene.collection.objects.link(wire)


def test_meshes_without_faces_are_skipped_silently(tmp_path):
    plane_under_light()
    add_faceless_meshes()
    pixels = render_to_pixels(bpy.context.scene, tmp_path / "faceless.exr")
    assert_plane_rendered(pixels)
    assert session.LAST_STATS["triangles"] == 2 and session.LAST_STATS["instances"] == 1
    assert not reports("WARNING") and not reports("ERROR")


def test_scene_where_no_mesh_has_faces_reports_an_error_naming_them(tmp_path):
    plane_under_light()
    add_faceless_meshes()
    bpy.data.objects.remove(bpy.data.objects["Plane"])
    message = render_error()
    assert "nothing to render" in message and "'Points', 'Wire' have no faces" in message
    assert_blender_still_renders(tmp_path)


# 5. A large scene.


def grid_mesh(name, quads_per_side):
    """A 2 x 2 grid at z = 0 of quads_per_side^2 quads (twice as many triangles), built
    with foreach_set: a million quads take about a second."""
    n = quads_per_side
    xs = np.linspace(-1.0, 1.0, n + 1, dtype=np.float32)
    gx, gy = np.meshgrid(xs, xs)
    vertices = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size, np.float32)], axis=1)
    first = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
    quads = np.stack([first, first + 1, first + n + 2, first + n + 1], axis=1).astype(np.int32)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.ravel())
    mesh.loops.add(quads.size)
    mesh.loops.foreach_set("vertex_index", quads.ravel())
    mesh.polygons.add(len(quads))
    mesh.polygons.foreach_set("loop_start", np.arange(0, quads.size, 4, dtype=np.int32))
    mesh.update()
    return mesh


def test_ten_million_triangles_render_and_report_their_memory(tmp_path):
    """Five linked duplicates of a 2M-triangle grid, exported as distinct world-space
    triangles: the native scene holds all 10M. About 20 s and 2 GB peak here, most of it
    the BVH build on 2 cores."""
    scene = plane_under_light(ortho_half=6.0)
    scene.tandem.samples = 1
    copies = 5
    quads_per_side = 1000
    grid = grid_mesh("Grid", quads_per_side)
    for k in range(copies):  # the last one straight under the light, 1.5 below it
        obj = bpy.data.objects.new(f"Grid {k}", grid)
        obj.location = ((k % 3) * 2.5 - 2.5, (k // 3) * 2.5 - 2.5, 0.5)
        scene.collection.objects.link(obj)
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    t0 = time.perf_counter()
    pixels = render_to_pixels(scene, tmp_path / "large.exr")
    seconds = time.perf_counter() - t0
    peak_growth = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - peak_before
    stats = session.LAST_STATS
    triangles = 2 + copies * 2 * quads_per_side**2
    assert stats["triangles"] == triangles and stats["instances"] == copies + 1 and stats["unique_meshes"] == 2
    # Memory: the exported arrays (12 B of indices, 36 B of corner normals, 4 B of
    # material per triangle, plus the vertices) and the BVH the render built.
    assert 52 * triangles < stats["export_bytes"] < 80 * triangles
    bvh = stats["trees"]["bvh"]
    assert bvh["built"] and bvh["bytes"] > 16 * triangles and bvh["seconds"] > 0
    # What is reported accounts for what the render used: the native copies of the arrays
    # and the tree build's scratch come on top, within the same size again.
    reported = stats["export_bytes"] + bvh["bytes"]
    assert peak_growth < 2.5 * reported, f"peak grew {peak_growth / 2**20:.0f} MiB, {reported / 2**20:.0f} MiB reported"
    assert not reports("ERROR")
    # The image is right: the default grey (0.8) grid under the light, the plane elsewhere.
    assert np.isfinite(pixels).all()
    # One jittered sample per 0.375-unit pixel: the centre block lies between the radiance
    # straight below the light and that at the block's far corner, (h / d)^3 of it.
    height, pixel = LIGHT_HEIGHT - 0.5, 12.0 / 32
    below = 0.8 / math.pi * WATTS / (4 * math.pi) / height**2
    corner = below * (height / math.hypot(pixel, pixel, height)) ** 3
    centre = pixels[15:17, 15:17, :3]
    assert np.all((corner * 0.999 <= centre) & (centre <= below * 1.001)), (centre, corner, below)
    print(
        f"{triangles:,} triangles: render {seconds:.1f} s, export {stats['export_bytes'] / 2**20:.0f} MiB, "
        f"BVH {bvh['bytes'] / 2**20:.0f} MiB in {bvh['seconds']:.1f} s, peak RSS +{peak_growth / 2**20:.0f} MiB"
    )


@pytest.mark.parametrize(
    ("failure", "expected"),
    [
        (MemoryError("Unable to allocate 9.3 GiB"), "Tandem ran out of memory: Unable to allocate 9.3 GiB"),
        (MemoryError(), "Tandem ran out of memory: not enough memory for this scene"),
        (TypeError("a bug"), "Tandem internal error: TypeError: a bug"),
    ],
    ids=["numpy out of memory", "bare MemoryError", "a bug"],
)
def test_a_failing_allocation_or_a_bug_ends_in_an_error_report(monkeypatch, tmp_path, failure, expected):
    plane_under_light()

    def export_fails(*_args):
        raise failure

    monkeypatch.setattr(session, "export_scene", export_fails)
    assert expected in render_error()
    assert reports("ERROR") and reports("ERROR")[0].startswith(expected)
    monkeypatch.undo()
    assert_blender_still_renders(tmp_path)


# 6. Cancelling mid-render.


class TileCountingEngine:
    """The render engine as _stream_tiles sees it, counting the tiles it was given."""

    def __init__(self, engine):
        self._engine = engine
        self.tiles = 0

    def begin_result(self, *args, **kwargs):
        self.tiles += 1
        return self._engine.begin_result(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._engine, name)


def test_cancel_after_the_first_tiles_stops_promptly_without_error(monkeypatch, tmp_path):
    scene = plane_under_light()
    scene.render.resolution_x = scene.render.resolution_y = 512
    scene.tandem.samples = 4096
    stream_tiles = session._stream_tiles
    monkeypatch.setattr(session, "_stream_tiles", lambda engine, *rest: stream_tiles(TileCountingEngine(engine), *rest))
    tiles_at_cancel = []

    def cancel_after_first_tiles(engine):
        if engine.tiles and not tiles_at_cancel:
            tiles_at_cancel.append(engine.tiles)
        return bool(engine.tiles)

    monkeypatch.setattr(session, "cancel_requested", cancel_after_first_tiles)
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False)  # no RuntimeError: cancelling is no error
    elapsed = time.perf_counter() - t0
    stats = session.LAST_STATS
    assert stats["cancelled"] and stats["stop_reason"] == "cancelled"
    assert tiles_at_cancel and 0 < stats["tiles_done"] < stats["tiles_total"]
    assert elapsed < 2.0, f"a cancelled render took {elapsed:.2f} s"
    assert not reports("ERROR")
    monkeypatch.undo()
    assert_blender_still_renders(tmp_path)


# 7. Many renders in a row.


def resident_kib():
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))


def datablock_counts():
    return {name: len(getattr(bpy.data, name)) for name in ("meshes", "images", "objects", "materials")}


def test_twenty_renders_in_a_row_do_not_grow_memory():
    """37k triangles per render: 2.2 MB of exported arrays and 2.6 MB of BVH, so a render
    that kept either would grow the resident set (about 300 MB) by over 10 % in 15 renders."""
    scene = plane_under_light()
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, segments=192, ring_count=96, location=(0, 0, 1))
    scene.render.resolution_x = scene.render.resolution_y = 64
    resident, datablocks = [], []
    for _ in range(20):
        bpy.ops.render.render(write_still=False)
        assert session.LAST_STATS["triangles"] == 2 + 192 * 94 * 2 + 2 * 192 and not reports("ERROR")
        resident.append(resident_kib())
        datablocks.append(datablock_counts())
    after_warm_up, after_all = resident[4], resident[19]
    assert after_all < 1.05 * after_warm_up, f"resident set in KiB after each render: {resident}"
    # The first render adds Blender's 'Render Result' image; no render adds anything after it.
    assert datablocks[0] == datablocks[19]


# 8. The user's .blend is never modified.


def test_rendering_an_opened_blend_leaves_the_file_untouched(tmp_path):
    plane_under_light()
    blend = tmp_path / "user" / "scene.blend"
    blend.parent.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    before = hashlib.sha256(blend.read_bytes()).hexdigest()
    mtime = blend.stat().st_mtime_ns
    bpy.ops.wm.open_mainfile(filepath=str(blend), load_ui=False)
    scene = bpy.context.scene
    assert scene.render.engine == "TANDEM" and bpy.data.filepath == str(blend)
    pixels = render_to_pixels(scene, tmp_path / "out.exr")
    assert_plane_rendered(pixels)
    assert hashlib.sha256(blend.read_bytes()).hexdigest() == before and blend.stat().st_mtime_ns == mtime
    assert sorted(p.name for p in blend.parent.iterdir()) == ["scene.blend"], "no backup or side file beside it"
