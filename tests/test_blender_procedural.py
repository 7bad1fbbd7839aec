"""Procedural textures (Checker and 3D fBM Noise), rendered by Tandem and by Cycles in the
same process: on the Base Color and through colour nodes, at Generated (the default) and
Object coordinates, with Detail, Roughness, Distortion and the Color output, and as a
bump's heights."""

import bpy
import numpy as np
import pytest
from blender_helpers import render_to_pixels
from test_blender_textures import _both, _compare, _textured_plane

import addon
from addon import session


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


def _plain_plane():
    """The textured test plane with nothing on its Base Color."""
    scene = _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    tree = bpy.data.materials["Textured"].node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    for node in [n for n in tree.nodes if n.type == "TEX_IMAGE"]:
        tree.nodes.remove(node)
    return scene, tree, bsdf


def _noise(tree, **inputs):
    node = tree.nodes.new("ShaderNodeTexNoise")
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    return node


def _through_ramp(tree, output, bsdf, high=(1.0, 0.8, 0.2, 1.0), positions=None):
    """`output` through a Color Ramp from dark blue to `high` (at `positions`, else the
    ramp's own) onto the Base Color."""
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    stops = ramp.color_ramp.elements
    stops[0].color = (0.05, 0.1, 0.4, 1.0)
    stops[1].color = high
    if positions is not None:
        stops[0].position, stops[1].position = positions
    tree.links.new(output, ramp.inputs["Fac"])
    tree.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])


def _assert_like_cycles(scene, tmp_path, label, median=0.01):
    """Tandem's render as Cycles' on the channel means (within 1 %) and per pixel (the
    median within `median`), and the pattern shows: the plane far from one flat shade."""
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, label)
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < median
    assert tandem.std(axis=(0, 1)).max() > 0.05 * tandem.mean()


def _setup_checker(tree, bsdf):
    checker = tree.nodes.new("ShaderNodeTexChecker")
    checker.inputs["Color1"].default_value = (0.9, 0.3, 0.1, 1.0)
    checker.inputs["Color2"].default_value = (0.1, 0.4, 0.8, 1.0)
    checker.inputs["Scale"].default_value = 3.0
    tree.links.new(checker.outputs["Color"], bsdf.inputs["Base Color"])


def _setup_noise_colour(tree, bsdf):
    noise = _noise(tree)
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])


def _setup_noise_ramp(tree, bsdf):
    """Noise Fac (Detail 3.5, Roughness 0.6, Distortion 0.4) through a Color Ramp, at Object
    coordinates scaled by a Mapping."""
    noise = _noise(tree, Scale=2.0, Detail=3.5, Roughness=0.6, Distortion=0.4)
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (1.5, 0.7, 1.0)
    tree.links.new(coordinates.outputs["Object"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], noise.inputs["Vector"])
    _through_ramp(tree, noise.outputs["Fac"], bsdf, positions=(0.35, 0.65))


def _setup_noise_roughness(tree, bsdf):
    """Rough metal whose Roughness is a Noise's Fac, not normalized (Detail 1)."""
    bsdf.inputs["Base Color"].default_value = (0.9, 0.6, 0.3, 1.0)
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.distribution = "GGX"
    noise = _noise(tree, Scale=3.0, Detail=1.0)
    noise.normalize = False
    tree.links.new(noise.outputs["Fac"], bsdf.inputs["Roughness"])


def _setup_noise_2d(tree, bsdf):
    """2D noise (of x and y) with Distortion, its Color at Object coordinates."""
    noise = _noise(tree, Scale=2.0, Detail=3.0, Distortion=0.5)
    noise.noise_dimensions = "2D"
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coordinates.outputs["Object"], noise.inputs["Vector"])
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])


def _setup_noise_bump(tree, bsdf):
    noise = _noise(tree, Scale=4.0, Detail=2.0)
    bump = tree.nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value = 0.2
    tree.links.new(noise.outputs["Fac"], bump.inputs["Height"])
    tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])


def _setup_checker_on_uvs(tree, bsdf):
    """A Checker read at Texture Coordinate's UV (the plane's UVs span it as Generated does,
    so a Mapping turns them: a checker misplaced onto Generated would show)."""
    _setup_checker(tree, bsdf)
    checker = next(n for n in tree.nodes if n.type == "TEX_CHECKER")
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    uv_map = bpy.data.objects["Plane"].data.uv_layers["UVMap"]
    corners = np.array([(0.2, 0.1), (1.3, 0.0), (1.0, 0.9), (0.1, 1.2)], np.float32)
    uv_map.uv.foreach_set("vector", corners.reshape(-1))
    tree.links.new(coordinates.outputs["UV"], checker.inputs["Vector"])


def _setup_noise_far_away(tree, bsdf):
    """A Noise read 1.5e6 from the origin (Cycles moves coordinates that large half a cell)."""
    noise = _noise(tree, Scale=3.0)
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (1.5e6, -2.5e6, 0.25)
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coordinates.outputs["Object"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], noise.inputs["Vector"])
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])


SETUPS = {
    "checker colour": _setup_checker,
    "noise colour": _setup_noise_colour,
    "noise through a ramp": _setup_noise_ramp,
    "noise on roughness": _setup_noise_roughness,
    "noise bump": _setup_noise_bump,
    "2D noise": _setup_noise_2d,
    "checker on UVs": _setup_checker_on_uvs,
    "noise far from the origin": _setup_noise_far_away,
}


@pytest.mark.parametrize("label", list(SETUPS))
def test_procedural_textures_match_cycles(tmp_path, label):
    scene, tree, bsdf = _plain_plane()
    SETUPS[label](tree, bsdf)
    bpy.data.objects["Light"].location = (2.5, -1.5, 2.0)
    _assert_like_cycles(scene, tmp_path, label, median=0.02)


@pytest.mark.parametrize(
    "gradient", ["LINEAR", "QUADRATIC", "EASING", "DIAGONAL", "SPHERICAL", "QUADRATIC_SPHERE", "RADIAL"]
)
def test_gradient_textures_match_cycles(tmp_path, gradient):
    """Each Gradient type at Object coordinates (the plane spans -2 .. 2, moved and scaled
    by a Mapping so the pattern crosses 0 and 1), through a Color Ramp."""
    scene, tree, bsdf = _plain_plane()
    node = tree.nodes.new("ShaderNodeTexGradient")
    node.gradient_type = gradient
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (0.3, 0.1, 0.0)
    mapping.inputs["Scale"].default_value = (0.45, 0.4, 1.0)
    tree.links.new(coordinates.outputs["Object"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], node.inputs["Vector"])
    _through_ramp(tree, node.outputs["Fac"], bsdf)
    _assert_like_cycles(scene, tmp_path, f"{gradient.lower()} gradient")


@pytest.mark.parametrize(
    ("feature", "metric", "output", "detail"),
    [
        ("F1", "EUCLIDEAN", "Distance", 0.0),
        ("F1", "EUCLIDEAN", "Color", 0.0),
        ("F2", "MANHATTAN", "Distance", 0.0),
        ("F1", "CHEBYCHEV", "Color", 0.0),
        ("F1", "MINKOWSKI", "Distance", 0.0),
        ("F1", "EUCLIDEAN", "Distance", 2.5),
    ],
)
def test_voronoi_textures_match_cycles(tmp_path, feature, metric, output, detail):
    """The Voronoi Texture's Distance (through a Color Ramp) or Color, F1 and F2, each
    metric, one octave or 2.5 (normalized)."""
    scene, tree, bsdf = _plain_plane()
    node = tree.nodes.new("ShaderNodeTexVoronoi")
    node.feature = feature
    node.distance = metric
    node.inputs["Scale"].default_value = 4.0
    node.inputs["Detail"].default_value = detail
    node.inputs["Randomness"].default_value = 0.8
    next(s for s in node.inputs if s.identifier == "Exponent").default_value = 1.5
    node.normalize = detail > 0.0
    if output == "Distance":
        _through_ramp(tree, node.outputs["Distance"], bsdf)
    else:
        tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    _assert_like_cycles(scene, tmp_path, f"Voronoi {feature} {metric.lower()} {output} detail {detail}")


@pytest.mark.parametrize(
    ("wave", "direction", "profile", "distortion"),
    [
        ("BANDS", "X", "SIN", 0.0),
        ("BANDS", "DIAGONAL", "SAW", 2.0),
        ("RINGS", "SPHERICAL", "TRI", 0.0),
        ("RINGS", "Z", "SIN", 4.0),
    ],
)
def test_wave_textures_match_cycles(tmp_path, wave, direction, profile, distortion):
    """Wave bands and rings, each profile, with and without the noise's distortion."""
    scene, tree, bsdf = _plain_plane()
    node = tree.nodes.new("ShaderNodeTexWave")
    node.wave_type = wave
    if wave == "BANDS":
        node.bands_direction = direction
    else:
        node.rings_direction = direction
    node.wave_profile = profile
    node.inputs["Scale"].default_value = 0.8
    node.inputs["Distortion"].default_value = distortion
    node.inputs["Phase Offset"].default_value = 0.7
    tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    _assert_like_cycles(scene, tmp_path, f"Wave {wave.lower()} {direction.lower()} {profile.lower()} {distortion}")


@pytest.mark.parametrize("noise_type", ["MULTIFRACTAL", "HYBRID_MULTIFRACTAL", "RIDGED_MULTIFRACTAL", "HETERO_TERRAIN"])
def test_noise_types_match_cycles(tmp_path, noise_type):
    """The Noise Texture's multifractal types (Detail 3.5, Roughness 0.6, Offset 0.8, Gain
    1.5 where they take them), their Fac scaled by a clamped Math Multiply."""
    scene, tree, bsdf = _plain_plane()
    noise = _noise(tree, Scale=3.0, Detail=3.5, Roughness=0.6)
    noise.noise_type = noise_type
    for identifier, value in (("Offset", 0.8), ("Gain", 1.5)):
        next(s for s in noise.inputs if s.identifier == identifier).default_value = value
    multiply = tree.nodes.new("ShaderNodeMath")
    multiply.operation = "MULTIPLY"
    multiply.use_clamp = True
    multiply.inputs[1].default_value = 0.25
    tree.links.new(noise.outputs["Fac"], multiply.inputs[0])
    tree.links.new(multiply.outputs[0], bsdf.inputs["Base Color"])
    _assert_like_cycles(scene, tmp_path, f"{noise_type.lower()} noise")


@pytest.mark.parametrize("output", ["Color", "Fac"])
def test_brick_texture_matches_cycles(tmp_path, output):
    """Bricks of two colours with mortar, every other row offset and every third squashed,
    at Object coordinates: the colour, or the mortar's Fac through a Color Ramp."""
    scene, tree, bsdf = _plain_plane()
    node = tree.nodes.new("ShaderNodeTexBrick")
    node.inputs["Color1"].default_value = (0.7, 0.25, 0.1, 1.0)
    node.inputs["Color2"].default_value = (0.4, 0.15, 0.05, 1.0)
    node.inputs["Mortar"].default_value = (0.8, 0.8, 0.75, 1.0)
    # Bricks and mortar a few pixels wide (thin lines alias differently under Cycles' pixel
    # filter and Tandem's).
    node.inputs["Scale"].default_value = 0.6
    node.inputs["Mortar Size"].default_value = 0.08
    node.inputs["Mortar Smooth"].default_value = 0.3
    node.inputs["Bias"].default_value = 0.2
    node.offset = 0.4
    node.squash = 0.7
    node.squash_frequency = 3
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coordinates.outputs["Object"], node.inputs["Vector"])
    if output == "Fac":
        _through_ramp(tree, node.outputs["Fac"], bsdf, high=(1.0, 1.0, 1.0, 1.0))
    else:
        tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    _assert_like_cycles(scene, tmp_path, f"Brick {output}")


def _deformed_grid():
    """The plane cut into a 9 x 9 grid and bent out of its square by a shape key."""
    import bmesh

    plane = bpy.data.objects["Plane"]
    mesh = bmesh.new()
    mesh.from_mesh(plane.data)
    bmesh.ops.subdivide_edges(mesh, edges=mesh.edges[:], cuts=8, use_grid_fill=True)
    mesh.to_mesh(plane.data)
    mesh.free()
    plane.shape_key_add(name="Basis")
    key = plane.shape_key_add(name="Bent")
    for point in key.data:
        x, y, z = point.co
        point.co = (1.2 * x + 0.3 * y, y + 0.2 * x * x, z)
    key.value = 1.0
    return plane


def test_generated_coordinates_follow_the_undeformed_mesh_as_in_cycles(tmp_path):
    """A Checker at Generated coordinates on a mesh a shape key deforms stays on the mesh
    (Blender's undeformed coordinates, as Cycles reads them); a modifier that changes the
    vertices (Subdivision) leaves the deformed mesh's, with a warning."""
    scene, tree, bsdf = _plain_plane()
    _setup_checker(tree, bsdf)
    plane = _deformed_grid()
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, "Generated on a shape key")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.01
    subdivision = plane.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels = subdivision.render_levels = 1
    scene.render.engine = "TANDEM"
    render_to_pixels(scene, tmp_path / "subdivided.exr")
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    assert any("Generated coordinates follow the modified mesh" in w for w in warnings), warnings


def test_noise_settings_tandem_does_not_render_warn(tmp_path):
    """A 4D Noise leaves its input at the unlinked value, with a warning."""
    scene, tree, bsdf = _plain_plane()
    noise = _noise(tree)
    noise.noise_dimensions = "4D"
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    render_to_pixels(scene, tmp_path / "tandem.exr")
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    assert any("4D Noise Texture; only 2D and 3D noise are supported" in w for w in warnings), warnings
