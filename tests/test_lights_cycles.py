"""Tandem against Cycles in the same process, for every Blender light type: each scene is
rendered by both (Cycles on the CPU, direct light only, no denoising, no adaptive
sampling, a one-pixel box filter; Principled BSDFs with no specular layer, so each light
is seen on Lambert surfaces alone) and the images must agree: every channel's mean within 2 %, and per
pixel within a bound away from shadow and cone edges (pixels where Cycles' image changes
fast are masked, since there a sub-pixel difference is a large relative one).

Also: emissive meshes as lights (Principled emission and the Emission shader, lighting
diffuse and glossy surfaces: Tandem samples emissive triangles as Cycles samples mesh
lights) and seen directly, and a perfect mirror (metallic 1, roughness 0; Cycles with one
glossy bounce)."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    Agreements,
    add_light,
    comparison_scene,
    engine_registered_for,
    render_tandem_and_cycles,
)

from tools import blender_scenes  # noqa: E402

SIZE = 64
TANDEM_SAMPLES = 512
CYCLES_SAMPLES = 512
WHITE = (0.8, 0.8, 0.8)
COLORED = (0.8, 0.35, 0.1)
# Agreement measured per case, printed at the end of the module (pytest -s).
MEASURED = Agreements()


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    yield from engine_registered_for(MEASURED)


def _new_scene(ortho_scale=4.0):
    return comparison_scene(SIZE, ortho_scale)


def _render_both(scene, tmp_path, **cycles_bounces):
    return render_tandem_and_cycles(scene, tmp_path, TANDEM_SAMPLES, CYCLES_SAMPLES, **cycles_bounces)


def _floor_with_blocker():
    """A 10 x 10 floor, white for x < 0 and coloured for x > 0, under a white slab that casts a shadow."""
    white = blender_scenes._principled("White", WHITE)
    colored = blender_scenes._principled("Colored", COLORED)
    blender_scenes._add_mesh_object(
        "White Floor", [(-5, -5, 0), (0, -5, 0), (0, 5, 0), (-5, 5, 0)], [(0, 1, 2, 3)], white
    )
    blender_scenes._add_mesh_object(
        "Colored Floor", [(0, -5, 0), (5, -5, 0), (5, 5, 0), (0, 5, 0)], [(0, 1, 2, 3)], colored
    )
    x0, x1, y0, y1, z0, z1 = -0.5, 0.3, -0.4, 0.4, 0.5, 0.6
    corners = [(x, y, z) for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)]
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    blender_scenes._add_mesh_object("Blocker", corners, faces, white)


TILT = (0.25, -0.15, 0.4)
LIGHTS = {
    "point radius": ("POINT", (0.6, -0.4, 2.0), (0, 0, 0), {"energy": 150.0, "shadow_soft_size": 0.25}),
    "point sphere": (
        "POINT",
        (0.6, -0.4, 2.0),
        (0, 0, 0),
        {"energy": 150.0, "shadow_soft_size": 0.25, "use_soft_falloff": False},
    ),
    "spot blend": (
        "SPOT",
        (0.3, 0.2, 3.0),
        (0.1, -0.1, 0.0),
        {"energy": 400.0, "spot_size": math.radians(50), "spot_blend": 0.4, "shadow_soft_size": 0.1},
    ),
    "sun angle": ("SUN", (0, 0, 5), (0.6, -0.3, 0.4), {"energy": 2.5, "angle": math.radians(8)}),
    "area square": ("AREA", (0.2, 0.1, 2.0), TILT, {"energy": 80.0, "shape": "SQUARE", "size": 1.0}),
    "area rectangle": (
        "AREA",
        (0.2, 0.1, 2.0),
        TILT,
        {"energy": 80.0, "shape": "RECTANGLE", "size": 1.2, "size_y": 0.4},
    ),
    "area disk": ("AREA", (0.2, 0.1, 2.0), TILT, {"energy": 80.0, "shape": "DISK", "size": 1.0}),
    "area ellipse": (
        "AREA",
        (0.2, 0.1, 2.0),
        TILT,
        {"energy": 80.0, "shape": "ELLIPSE", "size": 1.2, "size_y": 0.5},
    ),
}


@pytest.mark.parametrize("name", list(LIGHTS))
def test_light_type_matches_cycles(name, tmp_path):
    scene = _new_scene()
    _floor_with_blocker()
    kind, location, rotation, settings = LIGHTS[name]
    add_light(kind, location, rotation, color=(1.0, 0.9, 0.8), **settings)
    tandem, cycles = _render_both(scene, tmp_path)
    m = MEASURED.compare(name, tandem, cycles)
    assert m["mean_error"] < 0.02, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["kept"] > 0.6
    assert m["median"] < 0.01 and m["p95"] < 0.03, m
    # The blocker's shadow is there, in both.
    lum_t, lum_c = tandem.sum(axis=-1), cycles.sum(axis=-1)
    for lum in (lum_t, lum_c):
        assert (lum < 0.3 * np.percentile(lum, 90)).mean() > 0.01


def test_emission_seen_by_the_camera_matches_cycles(tmp_path):
    """An emissive quad over a floor lit by a point light and by the quad: its own pixels
    show its emission exactly (its base colour is black), the rest as Cycles."""
    scene = _new_scene()
    _floor_with_blocker()
    emitter = blender_scenes._principled("Emitter", (0.0, 0.0, 0.0))
    bsdf = next(n for n in emitter.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Emission Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    bsdf.inputs["Emission Strength"].default_value = 3.0
    blender_scenes._add_mesh_object(
        "Emitter", [(-1.2, 0.8, 1.0), (1.2, 0.8, 1.0), (1.2, 1.6, 1.0), (-1.2, 1.6, 1.0)], [(0, 1, 2, 3)], emitter
    )
    add_light("POINT", (0.6, -0.4, 2.0), energy=150.0)
    tandem, cycles = _render_both(scene, tmp_path)
    # The quad's pixels, one pixel in from its edges: x in [-1.2, 1.2], y in [0.8, 1.6] of [-2, 2].
    centres = (np.arange(SIZE) + 0.5) / SIZE * 4.0 - 2.0
    pixel = 4.0 / SIZE
    xs, ys = np.meshgrid(centres, centres)
    quad = (np.abs(xs) < 1.2 - pixel) & (ys > 0.8 + pixel) & (ys < 1.6 - pixel)
    m = MEASURED.compare("emission", tandem, cycles, quad)
    assert np.allclose(tandem[quad], (3.0, 1.5, 0.75), rtol=1e-5)
    assert m["mean_error"] < 0.02 and m["p95"] < 0.02, m
    m = MEASURED.compare("emission and the light it casts", tandem, cycles)
    assert m["mean_error"] < 0.005 and m["median"] < 0.01, m


def _emission_material(name, colour, strength, shader):
    """A material that only emits: a Principled BSDF with a black base, or an Emission shader."""
    if shader == "principled":
        material = blender_scenes._principled(name, (0.0, 0.0, 0.0))
        bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        bsdf.inputs["Emission Color"].default_value = (*colour, 1.0)
        bsdf.inputs["Emission Strength"].default_value = strength
        return material
    return blender_scenes._emission_material(name, colour, strength)


@pytest.mark.parametrize(
    ("shader", "roughness", "level"),
    [("principled", 0.5, 0.0), ("emission", 0.5, 0.0), ("principled", 0.5, 0.5), ("emission", 0.2, 0.5)],
)
def test_emissive_meshes_light_the_scene_as_in_cycles(shader, roughness, level, tmp_path):
    """No lights: an orange floor (Lambert, or with the specular layer, whose highlights
    the emitters make) lit by a tilted emissive panel beside the view and a small one above
    it, which the camera sees. Cycles samples both as mesh lights, Tandem as emitters."""
    scene = _new_scene()
    floor = blender_scenes._principled(
        "Floor", COLORED, ior=1.5, roughness=roughness, distribution="MULTI_GGX", specular_ior_level=level
    )
    blender_scenes._add_mesh_object("Floor", [(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], [(0, 1, 2, 3)], floor)
    panel = _emission_material("Panel", (1.0, 0.9, 0.7), 3.0, shader)
    blender_scenes._add_mesh_object(
        "Panel", [(2.5, -1, 0.2), (2.5, 1, 0.2), (2.2, 1, 1.5), (2.2, -1, 1.5)], [(0, 1, 2, 3)], panel
    )
    small = _emission_material("Small", (0.6, 0.8, 1.0), 5.0, shader)
    blender_scenes._add_mesh_object(
        "Small", [(-0.3, -0.3, 1.0), (0.3, -0.3, 1.0), (0.3, 0.3, 1.0), (-0.3, 0.3, 1.0)], [(0, 1, 2, 3)], small
    )
    tandem, cycles = _render_both(scene, tmp_path)
    m = MEASURED.compare(f"emissive meshes {shader} {roughness} {level}", tandem, cycles)
    # Measured within 0.01-0.02 %.
    assert m["mean_error"] < 0.005, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["median"] < 0.01 and m["p95"] < 0.03, m


def test_perfect_mirror_matches_cycles(tmp_path):
    """A mirror at 45 degrees (metallic 1, roughness 0) fills the view and shows a white and
    coloured wall lit by a point light: Cycles with one glossy bounce."""
    scene = _new_scene(ortho_scale=2.0)
    mirror = blender_scenes._principled("Mirror", (1.0, 1.0, 1.0), metallic=1.0)
    blender_scenes._add_mesh_object(
        "Mirror", [(-1.2, -1.2, -1.2), (1.2, -1.2, 1.2), (1.2, 1.2, 1.2), (-1.2, 1.2, -1.2)], [(0, 1, 2, 3)], mirror
    )
    white = blender_scenes._principled("White", WHITE)
    colored = blender_scenes._principled("Colored", COLORED)
    wall = [(-3, -3, -3), (-3, 0, -3), (-3, 0, 3), (-3, -3, 3)]
    blender_scenes._add_mesh_object("White Wall", wall, [(0, 1, 2, 3)], white)
    blender_scenes._add_mesh_object("Colored Wall", [(x, y + 3, z) for x, y, z in wall], [(0, 1, 2, 3)], colored)
    add_light("POINT", (-1.5, 0.3, 1.5), energy=60.0)
    tandem, cycles = _render_both(scene, tmp_path, max_bounces=1, glossy_bounces=1)
    m = MEASURED.compare("mirror", tandem, cycles)
    assert m["mean_error"] < 0.02, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["median"] < 0.01 and m["p95"] < 0.03, m
    # Both walls show: the white one in the bottom rows (y < 0), the coloured one at the top.
    bottom, top = cycles[: SIZE // 4].mean(axis=(0, 1)), cycles[-SIZE // 4 :].mean(axis=(0, 1))
    assert min(bottom[0], top[0]) > 0.01 and bottom[2] / bottom[0] > 0.9 and top[2] / top[0] < 0.2


def test_export_warns_once_about_what_is_not_modelled():
    from addon.export.lights import export_lights

    _new_scene()
    _floor_with_blocker()
    for k in range(2):
        add_light("AREA", (k, 0, 2), spread=math.radians(90), size=1.0, energy=10.0)
    add_light("SPOT", (0, 0, 3), use_square=True)
    sun = add_light("SUN", (0, 0, 5), energy=2.0, normalize=False, angle=0.0)
    if sun.data.node_tree is None:  # Blender 5.0 makes light node trees on demand, 5.1 always
        sun.data.use_nodes = True
    emission = next(n for n in sun.data.node_tree.nodes if n.bl_idname == "ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 2.0  # a tree that changes the light
    warnings = []
    exported = export_lights(bpy.context.evaluated_depsgraph_get(), warnings)
    assert exported.types == ["area", "area", "spot", "sun"]
    text = "\n".join(warnings)
    assert text.count("spread") == 1 and text.count("square spot") == 1 and text.count("node trees") == 1, text
    arrays = exported.arrays()
    # Area: P / (pi A) per unit colour; sun: W/m^2 as given.
    assert arrays["color"][0] == pytest.approx(np.full(3, 10.0 / math.pi), rel=1e-6)
    assert arrays["color"][3] == pytest.approx(np.full(3, 2.0), rel=1e-6)
    assert arrays["direction"][3] == pytest.approx([0.0, 0.0, -1.0], abs=1e-6)


def test_export_reads_the_scattering_each_light_lights():
    """Cycles' ray visibility of a light object (Diffuse, Glossy, Transmission, Camera) and
    its Multiple Importance are exported per light; a light that lights nothing and that
    nothing sees is left out."""
    from addon.export.lights import export_lights

    _new_scene()
    _floor_with_blocker()
    plain = add_light("POINT", (0, 0, 2), glossy=True, energy=10.0)
    no_diffuse = add_light("POINT", (1, 0, 2), glossy=True, energy=10.0)
    no_diffuse.visible_diffuse = False
    dark = add_light("POINT", (2, 0, 2), energy=10.0)  # add_light leaves glossy rays off
    dark.visible_diffuse = dark.visible_transmission = False
    no_diffuse.data.cycles.use_multiple_importance_sampling = False
    arrays = export_lights(bpy.context.evaluated_depsgraph_get(), []).arrays()
    assert plain.visible_transmission and len(arrays["type"]) == 2
    assert arrays["diffuse"].tolist() == [True, False] and arrays["glossy"].tolist() == [True, True]
    assert arrays["transmission"].tolist() == [True, True] and arrays["camera"].tolist() == [False, False]
    assert arrays["mis"].tolist() == [True, False]  # Cycles' Multiple Importance


# Lights beside the view, where a mirror at 45 degrees looking down sees (toward -x): each
# shining toward +x (Blender's local -Z turned by -90 degrees about y).
TOWARD_PLUS_X = (0.0, -math.pi / 2, 0.0)
SEEN_LIGHTS = {
    "area": ("AREA", (-2.5, 0.2, 0.1), TOWARD_PLUS_X, {"energy": 40.0, "size": 1.2}),
    "disk ellipse": (
        "AREA",
        (-2.5, 0.2, 0.1),
        TOWARD_PLUS_X,
        {"energy": 40.0, "shape": "ELLIPSE", "size": 1.4, "size_y": 0.8},
    ),
    "point disk": ("POINT", (-2.5, 0.3, 0.2), (0.0, 0.0, 0.0), {"energy": 200.0, "shadow_soft_size": 0.4}),
    "point sphere": (
        "POINT",
        (-2.5, 0.3, 0.2),
        (0.0, 0.0, 0.0),
        {"energy": 200.0, "shadow_soft_size": 0.4, "use_soft_falloff": False},
    ),
    "spot": ("SPOT", (-2.5, 0.3, 0.2), TOWARD_PLUS_X, {"energy": 300.0, "shadow_soft_size": 0.4, "spot_size": 1.0}),
    "sun": ("SUN", (-2.5, 0.0, 0.0), TOWARD_PLUS_X, {"energy": 3.0, "angle": math.radians(20.0)}),
}


@pytest.mark.parametrize("surface", ["mirror", "smooth plastic"])
@pytest.mark.parametrize("name", list(SEEN_LIGHTS))
def test_light_shapes_seen_in_a_smooth_reflection_match_cycles(name, surface, tmp_path):
    """A smooth mirror (or a black plastic: the specular layer alone, roughness 0) at 45
    degrees fills the view and reflects a light beside it (Glossy visibility on): its shape
    (area, ellipse, a point's disk or sphere, a spot's disk, the sun's disk) with the
    radiance it lights with, as Cycles' rays see lights (one glossy bounce)."""
    scene = _new_scene(ortho_scale=2.0)
    if surface == "mirror":
        material = blender_scenes._principled("Mirror", (1.0, 1.0, 1.0), metallic=1.0)
    else:
        material = blender_scenes._principled("Plastic", (0.0, 0.0, 0.0), ior=1.5, specular_ior_level=0.5)
    blender_scenes._add_mesh_object(
        "Mirror", [(-1.2, -1.2, -1.2), (1.2, -1.2, 1.2), (1.2, 1.2, 1.2), (-1.2, 1.2, -1.2)], [(0, 1, 2, 3)], material
    )
    kind, location, rotation, settings = SEEN_LIGHTS[name]
    add_light(kind, location, rotation, glossy=True, **settings)
    tandem, cycles = _render_both(scene, tmp_path, max_bounces=1, glossy_bounces=1)
    m = MEASURED.compare(f"{name} in a {surface}", tandem, cycles)
    assert (cycles.sum(axis=-1) > 0.01).mean() > 0.02, "the light is seen in Cycles' image"
    assert m["mean_error"] < 0.01, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"


@pytest.mark.parametrize("kind", ["AREA", "POINT"])
def test_a_light_seen_by_the_camera_matches_cycles(kind, tmp_path):
    """Camera visibility on: the camera sees the light's shape (an area light facing it, a
    point light's disk) and, through it, the lit floor it stands above, as in Cycles."""
    scene = _new_scene()
    _floor_with_blocker()
    settings = {"size": 1.0, "energy": 30.0} if kind == "AREA" else {"shadow_soft_size": 0.4, "energy": 100.0}
    # An area light turned over to face up, at the camera; a point light above the floor.
    rotation = (math.pi, 0.0, 0.0) if kind == "AREA" else (0.0, 0.0, 0.0)
    light = add_light(kind, (0.6, -0.9, 2.5), rotation, **settings)
    light.visible_camera = True
    if kind == "AREA":  # and a second one facing down, lighting the floor, that the camera does not see
        add_light("AREA", (-0.8, 0.9, 2.0), size=1.0, energy=60.0).visible_camera = True
    # Cycles' rays pass through the lights they see as a transparent bounce: with its
    # default 8 (the helper's 0 would end them there), as Tandem, which passes through.
    tandem, cycles = _render_both(scene, tmp_path, transparent_bounces=8)
    m = MEASURED.compare(f"{kind.lower()} light seen by the camera", tandem, cycles)
    assert (tandem.sum(axis=-1) > 3.0).mean() > 0.005, "the light's shape shows"
    assert m["mean_error"] < 0.01, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
