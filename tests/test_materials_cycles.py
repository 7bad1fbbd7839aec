"""Tandem against Cycles in the same process for the Principled inputs beyond the paper's
ideal surfaces: rough metal and rough glass (GGX), the specular layer over the diffuse
base, and alpha. Both render each scene (Cycles on the CPU, no denoising, no adaptive
sampling, a one-pixel box filter; Principled BSDFs without a specular layer except where
it is the subject) and every channel mean must agree within 2 % (tighter where measured
so), per pixel within a bound away from edges (tests/blender_helpers.py).

Metal and glass are rendered with both of Cycles' distributions: single-scatter "GGX" and
Blender's default "Multiscatter GGX", which adds back, by tables of GGX's albedo, the
energy of light that bounces between microfacets (Tandem: native/src/render/
ggx_albedo.h). Tandem's max depth N corresponds to N glossy and
N transmission bounces in Cycles (and max bounces N), its alpha pass-throughs to Cycles'
transparent bounces (8 in both)."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import blender_helpers as helpers  # noqa: E402

from tools import blender_scenes  # noqa: E402

SIZE = 64
SAMPLES = 512
WHITE = (0.8, 0.8, 0.8)
COLORED = (0.8, 0.35, 0.1)
GOLD = (0.95, 0.65, 0.3)
# Alpha surfaces a path crosses in Tandem (native kMaxTransparentBounces) and Cycles' default.
TRANSPARENT_BOUNCES = 8
# Agreement measured per case, printed at the end of the module (pytest -s).
MEASURED = helpers.Agreements()


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    yield from helpers.engine_registered_for(MEASURED)


def _quad(name, corners, material):
    return blender_scenes._add_mesh_object(name, corners, [(0, 1, 2, 3)], material)


def _walls():
    """A white and a coloured wall at x = -3 (y below and above 0), as the mirror test has."""
    white = blender_scenes._principled("White", WHITE)
    colored = blender_scenes._principled("Colored", COLORED)
    wall = [(-3, -3, -3), (-3, 0, -3), (-3, 0, 3), (-3, -3, 3)]
    _quad("White Wall", wall, white)
    _quad("Colored Wall", [(x, y + 3, z) for x, y, z in wall], colored)


def _checker_floor(z=0.0, cells=6, half=3.0):
    """A floor of white and coloured squares (a texture the pane above it blurs)."""
    white = blender_scenes._principled("White", WHITE)
    colored = blender_scenes._principled("Colored", COLORED)
    step = 2 * half / cells
    for i in range(cells):
        for j in range(cells):
            x0, y0 = -half + i * step, -half + j * step
            corners = [(x0, y0, z), (x0 + step, y0, z), (x0 + step, y0 + step, z), (x0, y0 + step, z)]
            _quad(f"Floor {i} {j}", corners, colored if (i + j) % 2 else white)


METAL_LIGHTS = {
    # A point light (radius 0: a delta, so Cycles lights the metal by light sampling alone, as Tandem).
    "point": ("POINT", (-1.5, 0.3, 1.5), (0.0, 0.0, 0.0), {"energy": 80.0, "shadow_soft_size": 0.0}),
    # A square area light above the metal, facing down.
    "area": ("AREA", (-0.4, 0.2, 2.2), (0.0, 0.0, 0.0), {"energy": 60.0, "size": 1.0}),
}


@pytest.mark.parametrize(
    ("roughness", "light", "distribution"),
    [
        (0.3, "point", "GGX"),
        (0.6, "area", "GGX"),
        (0.3, "area", "GGX"),
        (0.6, "point", "GGX"),
        (0.3, "area", "MULTI_GGX"),
        (0.6, "area", "MULTI_GGX"),
        (0.6, "point", "MULTI_GGX"),
        (1.0, "area", "MULTI_GGX"),
    ],
)
def test_rough_metal_matches_cycles(roughness, light, distribution, tmp_path):
    """Gold rough metal at 45 degrees fills the view: it shows the light's highlight (light
    sampling) and, blurred, a white and a coloured wall the light shines on (the reflected
    rays; Cycles with one glossy bounce), single-scatter or with Multiscatter GGX's energy
    compensation."""
    scene = helpers.comparison_scene(SIZE, ortho_scale=2.0)
    metal = blender_scenes._principled("Metal", GOLD, metallic=1.0, roughness=roughness, distribution=distribution)
    _quad("Metal", [(-1.2, -1.2, -1.2), (1.2, -1.2, 1.2), (1.2, 1.2, 1.2), (-1.2, 1.2, -1.2)], metal)
    _walls()
    kind, location, rotation, settings = METAL_LIGHTS[light]
    helpers.add_light(kind, location, rotation, glossy=True, **settings)
    tandem, cycles = helpers.render_tandem_and_cycles(
        scene, tmp_path, SAMPLES, SAMPLES, max_bounces=1, glossy_bounces=1
    )
    m = MEASURED.compare(f"metal {roughness} {light} {distribution}", tandem, cycles)
    # Multiscatter measured within 0.04 %: 0.5 % tells it from single scattering (1.4 % off
    # at roughness 0.3, 24 % at 0.6).
    tolerance = 0.005 if distribution == "MULTI_GGX" else 0.02
    assert m["mean_error"] < tolerance, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["median"] < 0.01 and m["p95"] < 0.03, m


def _emissive_walls():
    """Walls where _walls has them, black and emitting white and orange light: what the
    plastic's base sees by a diffuse bounce and its specular layer reflects, each path one
    bounce long. (Cycles continues a path by one closure sampled among all and weights it by
    all of them, so a bounce limit that stops the diffuse closure's paths and not the
    glossy one's would skew the lit walls' reflection by the base colour; paths that end at
    an emitter are complete in both renderers.)"""
    for name, colour, offset in (("White", WHITE, 0.0), ("Orange", COLORED, 3.0)):
        material = blender_scenes._principled(f"{name} Emitter", (0.0, 0.0, 0.0))
        bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        bsdf.inputs["Emission Color"].default_value = (*colour, 1.0)
        bsdf.inputs["Emission Strength"].default_value = 0.5
        wall = [(-3, -3 + offset, -3), (-3, offset, -3), (-3, offset, 3), (-3, -3 + offset, 3)]
        _quad(f"{name} Wall", wall, material)


@pytest.mark.parametrize(
    ("roughness", "light", "distribution", "level", "tint"),
    [
        (0.0, "point", "GGX", 0.5, (1.0, 1.0, 1.0)),
        (0.3, "area", "GGX", 0.5, (1.0, 1.0, 1.0)),
        (0.5, "point", "MULTI_GGX", 0.5, (1.0, 1.0, 1.0)),
        (0.5, "area", "MULTI_GGX", 0.5, (1.0, 1.0, 1.0)),
        (0.3, "area", "MULTI_GGX", 1.0, (1.0, 0.6, 0.3)),
        (0.8, "area", "MULTI_GGX", 0.5, (1.0, 1.0, 1.0)),
    ],
)
def test_specular_layer_matches_cycles(roughness, light, distribution, level, tint, tmp_path):
    """An orange Principled plastic (the specular layer of IOR 1.5 over the diffuse base;
    roughness 0.5 with Multiscatter GGX is Blender's default material) at 45 degrees fills
    the view: its base lit by the light and by two emitting walls (one diffuse bounce),
    darkened by what the layer reflects, and the layer showing the light's highlight (light
    sampling; the point light's is a delta where smooth) and the walls (the reflected rays)."""
    scene = helpers.comparison_scene(SIZE, ortho_scale=2.0)
    plastic = blender_scenes._principled(
        "Plastic",
        COLORED,
        ior=1.5,
        roughness=roughness,
        distribution=distribution,
        specular_ior_level=level,
        specular_tint=tint,
    )
    _quad("Plastic", [(-1.2, -1.2, -1.2), (1.2, -1.2, 1.2), (1.2, 1.2, 1.2), (-1.2, 1.2, -1.2)], plastic)
    _emissive_walls()
    kind, location, rotation, settings = METAL_LIGHTS[light]
    helpers.add_light(kind, location, rotation, glossy=True, **settings)
    tandem, cycles = helpers.render_tandem_and_cycles(
        scene, tmp_path, SAMPLES, SAMPLES, gi_bounces=1, max_bounces=1, glossy_bounces=1
    )
    m = MEASURED.compare(f"specular layer {roughness} {light} {distribution} {level} {tint}", tandem, cycles)
    assert m["mean_error"] < 0.005, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["median"] < 0.01 and m["p95"] < 0.03, m


@pytest.mark.parametrize(
    ("roughness", "tint", "distribution"),
    [
        (0.2, (1.0, 1.0, 1.0), "GGX"),
        (0.5, (1.0, 1.0, 1.0), "GGX"),
        (0.2, (0.5, 0.8, 1.0), "GGX"),
        (0.0, (0.5, 0.8, 1.0), "GGX"),
        (0.5, (1.0, 1.0, 1.0), "MULTI_GGX"),
        (0.5, (0.5, 0.8, 1.0), "MULTI_GGX"),
    ],
)
def test_rough_glass_pane_matches_cycles(roughness, tint, distribution, tmp_path):
    """A glass slab (IOR 1.5, 0.1 thick; rough or smooth, clear or tinted) over a checkered
    floor that a point light beside it lights from under the slab's edge (glass casts full
    shadows in both): the floor is seen through two refractions (Cycles with two
    transmission bounces), each tinted by the square root of the base colour, and the slab's
    top reflects the light (light sampling, where rough)."""
    scene = helpers.comparison_scene(SIZE, ortho_scale=2.0)
    _checker_floor()
    glass = blender_scenes._principled(
        "Glass", tint, transmission=1.0, ior=1.5, roughness=roughness, distribution=distribution
    )
    blender_scenes._add_mesh_object("Pane", *blender_scenes._box((-0.6, -0.6, 0.5), (0.6, 0.6, 0.6)), glass)
    helpers.add_light("POINT", (4.0, 0.5, 1.5), glossy=True, energy=400.0, shadow_soft_size=0.0)
    tandem, cycles = helpers.render_tandem_and_cycles(
        scene, tmp_path, SAMPLES, SAMPLES, max_depth=2, max_bounces=2, glossy_bounces=2, transmission_bounces=2
    )
    m = MEASURED.compare(f"glass {roughness} {tint} {distribution}", tandem, cycles)
    # Multiscatter measured within 0.27 %: 1 % tells it from single scattering (2.9 % off).
    tolerance = 0.01 if distribution == "MULTI_GGX" else 0.02
    assert m["mean_error"] < tolerance, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    # Two rough refractions leave more noise at these samples than one reflection.
    assert m["median"] < 0.01 and m["p95"] < 0.05, m


def test_normal_map_lit_by_emitters_and_a_bounce_matches_cycles(tmp_path):
    """A white plane whose Normal comes from a tangent-space normal map of ripples, tilted
    45 degrees to face two emitting walls (emitter samples and bounces that find them, one
    bounce long): the map's shadowing weighs the emitter samples and the GI bounces as
    Cycles' bump_shadowing_term weighs its light samples and BSDF samples."""
    from test_blender_textures import _normal_map_image

    scene = helpers.comparison_scene(SIZE, ortho_scale=2.0)
    white = blender_scenes._principled("Rippled", WHITE)
    tree = white.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    image = tree.nodes.new("ShaderNodeTexImage")
    image.image = _normal_map_image()
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(image.outputs["Color"], normal_map.inputs["Color"])
    tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    plane = _quad("Rippled", [(-1.2, -1.2, -1.2), (1.2, -1.2, 1.2), (1.2, 1.2, 1.2), (-1.2, 1.2, -1.2)], white)
    uv = plane.data.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32).reshape(-1))
    _emissive_walls()
    tandem, cycles = helpers.render_tandem_and_cycles(scene, tmp_path, SAMPLES, SAMPLES, gi_bounces=1, max_bounces=1)
    m = MEASURED.compare("normal map under emitters", tandem, cycles)
    # Measured 0.02 % on the means; all its light comes from the sampled walls, whose noise
    # at these samples leaves the per-pixel median near 1.3 %.
    assert m["mean_error"] < 0.005, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["median"] < 0.025 and m["p95"] < 0.07, m


def test_mirrored_glass_ball_matches_cycles(tmp_path):
    """A rough glass ball (IOR 1.5) over the checkered floor, its object scaled by -1
    (mirrored): its triangles are wound the other way, and the export winds them back (as
    Cycles flips a negatively scaled object's geometric normals), so each face still knows
    which side is the glass. Left wound as they were, the ball refracted as a bubble of air
    in glass."""
    scene = helpers.comparison_scene(SIZE, ortho_scale=2.0)
    _checker_floor()
    glass = blender_scenes._principled("Glass", (1.0, 1.0, 1.0), transmission=1.0, ior=1.5, roughness=0.2)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=0.5, location=(0.0, 0.0, 0.6))
    ball = bpy.context.active_object
    ball.data.materials.append(glass)
    blender_scenes.shade_smooth(ball)
    ball.scale = (-1.0, 1.0, 1.0)
    helpers.add_light("POINT", (4.0, 0.5, 1.5), glossy=True, energy=400.0, shadow_soft_size=0.0)
    tandem, cycles = helpers.render_tandem_and_cycles(
        scene, tmp_path, SAMPLES, SAMPLES, max_depth=2, max_bounces=2, glossy_bounces=2, transmission_bounces=2
    )
    m = MEASURED.compare("mirrored glass ball", tandem, cycles)
    assert m["mean_error"] < 0.02, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["median"] < 0.01 and m["p95"] < 0.05, m


def _alpha_plane_over_floor():
    """A coloured floor (x < 0.6) and, above it, a white alpha 0.5 plane (x in [-1.5, 1.2],
    |y| < 1.2) that casts a half shadow and reaches past the floor's edge; a point light."""
    colored = blender_scenes._principled("Colored", COLORED)
    _quad("Floor", [(-5, -5, 0), (0.6, -5, 0), (0.6, 5, 0), (-5, 5, 0)], colored)
    veil = blender_scenes._principled("Veil", WHITE, alpha=0.5)
    _quad("Veil", [(-1.5, -1.2, 0.6), (1.2, -1.2, 0.6), (1.2, 1.2, 0.6), (-1.5, 1.2, 0.6)], veil)
    helpers.add_light("POINT", (0.2, -0.3, 2.5), energy=150.0, shadow_soft_size=0.0)


def test_alpha_plane_and_its_shadow_match_cycles(tmp_path):
    """Through a half-transparent plane the floor shows at half weight, lit by half the
    light (transparent shadows); Cycles with its default 8 transparent bounces."""
    scene = helpers.comparison_scene(SIZE, ortho_scale=3.0)
    _alpha_plane_over_floor()
    tandem, cycles = helpers.render_tandem_and_cycles(
        scene, tmp_path, SAMPLES, SAMPLES, max_depth=0, transparent_bounces=TRANSPARENT_BOUNCES
    )
    m = MEASURED.compare("alpha 0.5", tandem, cycles)
    assert m["mean_error"] < 0.02, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["median"] < 0.01 and m["p95"] < 0.03, m


def test_film_alpha_through_an_alpha_plane_matches_cycles(tmp_path):
    """With a transparent film the sky is left out: alpha 0.5 where the plane is over the
    sky, 1 where the floor is, 0 elsewhere, and the colour is the plane's half over the sky."""
    scene = helpers.comparison_scene(SIZE, ortho_scale=3.0)
    _alpha_plane_over_floor()
    blender_scenes._set_world((0.2, 0.3, 0.4))  # a sky that must not show...
    # ...nor light anything: Tandem's world lights surfaces only through AO and GI rays.
    bpy.context.scene.world.cycles_visibility.diffuse = False
    bpy.context.scene.world.cycles_visibility.glossy = False
    scene.render.film_transparent = True
    scene.render.engine = "TANDEM"
    scene.tandem.samples = 64
    scene.tandem.max_depth = 0
    tandem = helpers.render_to_pixels(scene, tmp_path).astype(np.float64)
    helpers.use_cycles(scene, 64, transparent_bounces=TRANSPARENT_BOUNCES)
    cycles = helpers.render_to_pixels(scene, tmp_path).astype(np.float64)
    # Pixel centres in world units: the view is [-1.5, 1.5]^2.
    centres = (np.arange(SIZE) + 0.5) / SIZE * 3.0 - 1.5
    xs, ys = np.meshgrid(centres, centres)
    pixel = 3.0 / SIZE
    over_sky = (xs > 0.6 + pixel) & (xs < 1.2 - pixel) & (np.abs(ys) < 1.2 - pixel)
    sky = (xs > 1.2 + pixel) | ((xs > 0.6 + pixel) & (np.abs(ys) > 1.2 + pixel))
    on_floor = xs < 0.6 - pixel
    for image in (tandem, cycles):
        assert np.all(image[sky] == 0.0)  # no colour, no coverage
        assert np.allclose(image[on_floor][:, 3], 1.0, atol=1e-6)
    # Tandem weighs the pass-through, so its alpha is exact; Cycles picks the transparent
    # closure at random, so its alpha is 0.5 on average over the samples.
    assert np.all(tandem[over_sky][:, 3] == 0.5)
    assert abs(cycles[over_sky][:, 3].mean() - 0.5) < 0.005 and np.allclose(cycles[over_sky][:, 3], 0.5, atol=0.05)
    m = MEASURED.compare("film alpha", tandem[..., :3], cycles[..., :3])
    assert m["mean_error"] < 0.02, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"


# A low-poly sphere shaded smooth: near its outline the interpolated normals lean far
# from the facets', so the mirror image of the view about them points into the surface, and
# near its terminator a light lies above the round surface they describe but below the
# neighbouring facets.
LOW_POLY_SEGMENTS = 12
SPHERE_WORLD = (0.3, 0.3, 0.3)
ORANGE = (0.9, 0.5, 0.2)


def _low_poly_sphere(color, metallic=0.0, roughness=0.0, level=0.0):
    """A 12-segment UV sphere shaded smooth, of one Principled material, in the comparison view."""
    scene = helpers.comparison_scene(SIZE, ortho_scale=2.6)
    material = blender_scenes._principled(
        "Sphere", color, metallic=metallic, roughness=roughness, specular_ior_level=level
    )
    bpy.ops.mesh.primitive_uv_sphere_add(segments=LOW_POLY_SEGMENTS, ring_count=LOW_POLY_SEGMENTS // 2, radius=1.0)
    sphere = bpy.context.active_object
    sphere.data.materials.append(material)
    blender_scenes.shade_smooth(sphere)
    return scene


@pytest.mark.parametrize(
    ("case", "color", "metallic", "roughness", "level"),
    [
        ("mirror", ORANGE, 1.0, 0.0, 0.0),
        ("rough metal", ORANGE, 1.0, 0.3, 0.0),
        # Black, so that the layer is the whole surface: over a lit base, Cycles' choice of
        # one closure per bounce would tint the layer's reflection of the world by the base
        # (_emissive_walls).
        ("black plastic", (0.0, 0.0, 0.0), 0.0, 0.3, 0.5),
        ("lambert", ORANGE, 0.0, 0.0, 0.0),
    ],
)
def test_smooth_low_poly_sphere_matches_cycles(case, color, metallic, roughness, level, tmp_path):
    """Two Cycles corrections of coarse smooth-shaded meshes, both on by default. Bump Map
    Correction turns the specular lobes' normal toward the facet's where it would reflect
    the view into the surface (before it was modelled, over the sphere: mirror 4.2 %, rough
    metal 0.7 %, black plastic 2.1 % off). The shadow terminator's Geometry Offset (0.1)
    starts shadow rays that leave close to a facet's plane from the round surface the
    normals describe (before: Lambert 0.55 % off, the outline of its shadow following the
    facets). A 12-segment sphere in a grey world: an orange mirror (which reflects only the
    world), orange rough metal, black plastic and an orange Lambert surface lit by an area
    light beside it. The means are taken over the sphere's pixels."""
    scene = _low_poly_sphere(color, metallic, roughness, level)
    blender_scenes._set_world(SPHERE_WORLD)
    # Reflected, not lighting the base: Tandem's world lights surfaces only through AO and GI rays.
    bpy.context.scene.world.cycles_visibility.diffuse = False
    if case != "mirror":
        helpers.add_light("AREA", (2.0, 1.0, 3.0), (-0.3, 0.6, 0.0), glossy=True, energy=300.0, size=1.0)
    tandem, cycles = helpers.render_tandem_and_cycles(
        scene, tmp_path, SAMPLES, SAMPLES, max_bounces=1, glossy_bounces=1
    )
    on_sphere = np.abs(cycles - np.array(SPHERE_WORLD)).max(axis=-1) > 1e-3
    assert on_sphere.mean() > 0.3  # the sphere fills the middle of the view
    m = MEASURED.compare(f"low-poly {case}", tandem, cycles, on_sphere)
    assert m["mean_error"] < 0.002, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
    assert m["p95"] < 0.01, m


def test_smooth_low_poly_sphere_lit_by_the_world_through_a_bounce_matches_cycles(tmp_path):
    """Diffuse bounces are drawn about the shading normal; where a coarse mesh's bent normal
    puts one below the facet it ends, as in Cycles. An orange Lambert sphere lit by a grey
    world through one bounce (mirrored back above the facet instead, such bounces made it
    0.84 % brighter than Cycles)."""
    scene = _low_poly_sphere(ORANGE)
    blender_scenes._set_world(SPHERE_WORLD)
    tandem, cycles = helpers.render_tandem_and_cycles(
        scene, tmp_path, SAMPLES, SAMPLES, max_depth=1, gi_bounces=1, max_bounces=1
    )
    on_sphere = np.abs(cycles - np.array(SPHERE_WORLD)).max(axis=-1) > 1e-3
    m = MEASURED.compare("low-poly world bounce", tandem, cycles, on_sphere)
    assert m["mean_error"] < 0.002, f"channel means: Tandem {m['mean_t']}, Cycles {m['mean_c']}"
