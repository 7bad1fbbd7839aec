"""Image textures on the Base Color, rendered by Tandem and by Cycles in the same process:
float (linear) and 8-bit sRGB images, the UV map a UV Map node names, and the warnings
for texture setups Tandem does not read."""

import bpy
import numpy as np
import pytest
from blender_helpers import render_to_pixels, use_cycles

import addon
from addon import session
from tools import blender_scenes

SIZE = 48
SAMPLES = 32


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


def _textured_plane(make_image, uv_map=None, second_uv_scale=None):
    """A fresh scene: a 4 x 4 plane filling an orthographic view from above, its Base Color
    from the image `make_image()` makes, through UVs (0..1 over the plane; a second map
    'Tiled' scaled by `second_uv_scale`)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    image = make_image()
    material = blender_scenes._principled("Textured", (0.8, 0.8, 0.8))
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    if uv_map:
        uv_node = tree.nodes.new("ShaderNodeUVMap")
        uv_node.uv_map = uv_map
        tree.links.new(uv_node.outputs["UV"], node.inputs["Vector"])
    obj = blender_scenes._add_mesh_object(
        "Plane", [(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], [(0, 1, 2, 3)], material
    )
    uv = obj.data.uv_layers.new(name="UVMap")
    corners = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32)
    uv.uv.foreach_set("vector", corners.reshape(-1))
    if second_uv_scale:
        tiled = obj.data.uv_layers.new(name="Tiled")
        tiled.uv.foreach_set("vector", (corners * second_uv_scale).reshape(-1))
    blender_scenes._add_point_light("Light", (0.3, -0.2, 3.0), 1000.0)
    _view_from_above(scene, SAMPLES)
    return scene


def _view_from_above(scene, samples):
    """An orthographic camera over the 4 x 4 plane at z = 0, a black world, Tandem at SIZE²."""
    camera = blender_scenes._add_camera((0, 0, 10), (0, 0, 0), (0, 1, 0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 4.0
    blender_scenes._set_world((0.0, 0.0, 0.0), strength=0.0)
    scene.render.engine = "TANDEM"
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.tandem.samples = samples


def _both(scene, tmp_path):
    tandem = render_to_pixels(scene, tmp_path / "tandem.exr")[..., :3].astype(np.float64)
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    use_cycles(scene, SAMPLES)
    cycles = render_to_pixels(scene, tmp_path / "cycles.exr")[..., :3].astype(np.float64)
    return tandem, cycles, warnings


def _float_image(rng, width=12, height=9):
    """A maker of a float (linear) image of random colours."""
    colors = rng.uniform(0.05, 1.0, (height, width, 3))

    def make():
        image = bpy.data.images.new("Random", width, height, float_buffer=True)
        pixels = np.ones((height, width, 4), np.float32)
        pixels[..., :3] = colors
        image.pixels.foreach_set(pixels.reshape(-1))
        image.pack()  # keep the pixels through the render (a generated image has no file)
        return image

    return make


def test_float_texture_matches_cycles(tmp_path, rng):
    tandem, cycles, warnings = _both(_textured_plane(_float_image(rng)), tmp_path)
    assert not warnings
    means = tandem.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))
    assert np.abs(means - 1).max() < 0.02, means
    relative = np.abs(tandem - cycles).sum(axis=-1) / np.maximum(cycles.sum(axis=-1), 1e-3)
    print(
        f"\nfloat texture vs Cycles: channel means off by {100 * np.abs(means - 1).max():.2f} %, per pixel "
        f"median {100 * np.median(relative):.2f} %, p95 {100 * np.percentile(relative, 95):.2f} %"
    )
    assert np.median(relative) < 0.02 and np.percentile(relative, 95) < 0.06
    # The texture shows: the image is far from a flat colour.
    assert tandem.std(axis=(0, 1)).min() > 0.1 * tandem.mean()


def test_srgb_byte_texture_is_decoded_to_linear_like_cycles(tmp_path):
    def make():
        image = bpy.data.images.new("Ramp", 32, 4)  # 8-bit, colour space sRGB
        assert image.colorspace_settings.name == "sRGB" and not image.is_float
        ramp = np.linspace(0.0, 1.0, 32, dtype=np.float32)
        pixels = np.ones((4, 32, 4), np.float32)
        pixels[..., 0] = ramp
        pixels[..., 1] = ramp[::-1]
        pixels[..., 2] = 0.5
        image.pixels.foreach_set(pixels.reshape(-1))
        image.pack()
        return image

    tandem, cycles, warnings = _both(_textured_plane(make), tmp_path)
    assert not warnings
    means = tandem.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))
    # Undecoded sRGB 0.5 would be 2.4x too bright in blue; decoded after interpolation, as
    # Cycles decodes, it agrees (measured 0.03 %; decoding before interpolation gave 1.6 %).
    print(f"\nsRGB texture vs Cycles: channel means off by {100 * np.abs(means - 1).max():.2f} %")
    assert np.abs(means - 1).max() < 0.005, means


@pytest.mark.parametrize(
    ("interpolation", "extension"),
    [
        ("Closest", "REPEAT"),
        ("Linear", "MIRROR"),
        ("Closest", "MIRROR"),
        ("Cubic", "REPEAT"),
        ("Smart", "EXTEND"),
        ("Cubic", "CLIP"),
    ],
)
def test_closest_interpolation_and_mirror_extension_match_cycles(tmp_path, rng, interpolation, extension):
    """Nearest texels and mirrored tiling as the Image Texture node sets them, through UVs
    that tile the image 2.5 times from an offset: texel for texel as Cycles (pixels across a
    texel's edge average a step, which the samples resolve to their noise)."""
    scene = _textured_plane(_float_image(rng, 5, 4), uv_map="Tiled", second_uv_scale=2.5)
    tree = bpy.data.materials["Textured"].node_tree
    node = next(n for n in tree.nodes if n.type == "TEX_IMAGE")
    node.interpolation = interpolation
    node.extension = extension
    next(n for n in tree.nodes if n.type == "UVMAP").uv_map = "Tiled"
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, f"{interpolation} {extension}")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.01


def _coordinate_chain(tree, image_node, kind):
    """Nodes between the UV map and `image_node` that turn, scale and move the UVs:
    a Mapping node of type `kind` fed by Texture Coordinate's UV (what Node Wrangler's
    Ctrl+T sets up), or for "chain" the 'Tiled' UV map through a Vector Math Multiply, a
    reroute, a Point Mapping and a constant minus the result; for "constant" a Mapping
    with nothing on its Vector."""
    links = tree.links
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (0.3, -0.2, 0.1)
    mapping.inputs["Rotation"].default_value = (0.3, 0.2, 0.6)
    mapping.inputs["Scale"].default_value = (2.5, 1.5, 1.3)
    if kind == "constant":  # the Mapping's Vector unlinked: one point of the image everywhere
        links.new(mapping.outputs["Vector"], image_node.inputs["Vector"])
        return
    if kind != "chain":
        mapping.vector_type = kind
        coordinates = tree.nodes.new("ShaderNodeTexCoord")
        links.new(coordinates.outputs["UV"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], image_node.inputs["Vector"])
        return
    uv_node = tree.nodes.new("ShaderNodeUVMap")
    uv_node.uv_map = "Tiled"
    multiply = tree.nodes.new("ShaderNodeVectorMath")
    multiply.operation = "MULTIPLY"
    multiply.inputs[1].default_value = (1.5, 0.7, 1.0)
    reroute = tree.nodes.new("NodeReroute")
    subtract = tree.nodes.new("ShaderNodeVectorMath")
    subtract.operation = "SUBTRACT"
    subtract.inputs[0].default_value = (0.25, 0.5, 0.0)
    links.new(uv_node.outputs["UV"], multiply.inputs[0])
    links.new(multiply.outputs["Vector"], reroute.inputs[0])
    links.new(reroute.outputs[0], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], subtract.inputs[1])
    links.new(subtract.outputs["Vector"], image_node.inputs["Vector"])


@pytest.mark.parametrize("kind", ["POINT", "TEXTURE", "VECTOR", "chain", "constant"])
def test_mapping_and_vector_math_on_texture_coordinates_match_cycles(tmp_path, rng, kind):
    """Texture coordinates turned (about all three axes), scaled and moved by a Mapping
    node of each affine type, and by a chain of Vector Math, reroute and Mapping nodes:
    the image lands where Cycles puts it."""
    scene = _textured_plane(_float_image(rng, 6, 5), second_uv_scale=1.7 if kind == "chain" else None)
    tree = bpy.data.materials["Textured"].node_tree
    image_node = next(n for n in tree.nodes if n.type == "TEX_IMAGE")
    _coordinate_chain(tree, image_node, kind)
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, f"Mapping {kind}")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.02 and np.percentile(relative, 95) < 0.1
    # The mapping matters: without it the image lies elsewhere.
    scene.render.engine = "TANDEM"
    tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], image_node.inputs["Vector"])
    plain = _render_rgb(scene, tmp_path)
    changed = _relative_change(plain, tandem)
    assert np.median(changed) > 0.1
    if kind == "constant":
        # Every point reads the one texel under the Mapping's location: one hue, which the
        # white light's falloff leaves alone.
        def hues(pixels):
            return (pixels / np.maximum(pixels.sum(axis=-1, keepdims=True), 1e-6)).reshape(-1, 3)

        assert hues(tandem).std(axis=0).max() < 0.1 * hues(plain).std(axis=0).max()


@pytest.mark.parametrize("output", ["Generated", "Object"])
def test_generated_and_object_coordinates_match_cycles(tmp_path, rng, output):
    """An image read at Texture Coordinate's Generated (the mesh's bounds mapped to 0..1)
    or Object coordinates (its own space, tiled by the Repeat extension), through a
    Mapping, on a plane whose mesh is off-centre and whose object is turned and scaled:
    the image lies where Cycles puts it."""
    scene = _textured_plane(_float_image(rng, 6, 5))
    plane = bpy.data.objects["Plane"]
    for vertex, co in zip(
        plane.data.vertices, [(-1.5, -2.5, 0), (2.5, -2.5, 0), (2.5, 1.5, 0), (-1.5, 1.5, 0)], strict=True
    ):
        vertex.co = co
    plane.location = (-0.5, 0.5, 0.0)
    plane.rotation_euler = (0.0, 0.0, 0.3)
    plane.scale = (1.1, 0.9, 1.0)
    tree = bpy.data.materials["Textured"].node_tree
    image_node = next(n for n in tree.nodes if n.type == "TEX_IMAGE")
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, 0.4)
    mapping.inputs["Scale"].default_value = (1.5, 1.2, 1.0)
    tree.links.new(coordinates.outputs[output], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], image_node.inputs["Vector"])
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, f"{output} coordinates")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.02 and np.percentile(relative, 95) < 0.1
    # The coordinates matter: through the other kind the image lies elsewhere (the UVs
    # span the quad as its Generated coordinates do).
    scene.render.engine = "TANDEM"
    tree.links.new(coordinates.outputs["Object" if output == "Generated" else "Generated"], mapping.inputs["Vector"])
    changed = _change_from(scene, tmp_path, tandem)
    assert np.median(changed) > 0.1


def test_uv_map_node_selects_the_named_map(tmp_path, rng):
    scene = _textured_plane(_float_image(rng, 4, 4), uv_map="Tiled", second_uv_scale=3.0)
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    relative = np.abs(tandem - cycles).sum(axis=-1) / np.maximum(cycles.sum(axis=-1), 1e-3)
    assert np.median(relative) < 0.02
    # And the choice matters: the same material through the plain map renders otherwise.
    scene.render.engine = "TANDEM"
    next(n for n in bpy.data.materials["Textured"].node_tree.nodes if n.type == "UVMAP").uv_map = "UVMap"
    changed = _change_from(scene, tmp_path, tandem)
    assert np.median(changed) > 0.1


def test_unsupported_texture_setups_warn_once_and_render(tmp_path):
    scene = _textured_plane(_float_image(np.random.default_rng(3), 4, 4))
    material = bpy.data.materials["Textured"]
    tree = material.node_tree
    node = next(n for n in tree.nodes if n.type == "TEX_IMAGE")
    node.projection = "BOX"
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coordinates.outputs["Camera"], node.inputs["Vector"])
    render_to_pixels(scene, tmp_path / "tandem.exr")
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    assert any("projection 'BOX' is rendered as 'Flat'" in w for w in warnings)
    assert any("Texture Coordinate's Camera are not supported" in w for w in warnings)
    assert session.LAST_STATS["samples"] == SAMPLES

    # A procedural texture on the Base Color: its unlinked value, with a warning.
    noise = tree.nodes.new("ShaderNodeTexMagic")
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    render_to_pixels(scene, tmp_path / "noise.exr")
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    assert sum("Base Color comes from" in w for w in warnings) == 1


def test_scene_without_textures_exports_no_uvs():
    from addon.export import export_scene

    _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    for link in list(bsdf.inputs["Base Color"].links):
        material.node_tree.links.remove(link)
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), SIZE, SIZE)
    assert exported.mesh.corner_uvs is None and "textures" not in exported.materials.arrays()


def test_material_without_a_principled_bsdf_uses_its_viewport_colour_metallic_and_roughness():
    from addon.export.materials import surface_of

    bpy.ops.wm.read_factory_settings(use_empty=True)
    material = bpy.data.materials.new("Viewport only")
    material.node_tree.nodes.clear()  # no output, no BSDF: only the viewport display settings
    material.diffuse_color = (0.2, 0.4, 0.6, 1.0)
    material.metallic = 0.7
    material.roughness = 0.35
    warnings = []
    surface = surface_of(material, warnings)
    assert surface.base_color == pytest.approx((0.2, 0.4, 0.6)) and surface.metallic == pytest.approx(0.7)
    assert surface.roughness == pytest.approx(0.35) and surface.alpha == 1.0
    assert not warnings


def _factor_image(name, values, alpha=None):
    """A float Non-Color image of the given grey values (height, width), with an alpha
    channel of `alpha` (same shape; 1 where None)."""
    height, width = values.shape
    image = bpy.data.images.new(name, width, height, float_buffer=True, alpha=alpha is not None)
    image.colorspace_settings.name = "Non-Color"
    pixels = np.ones((height, width, 4), np.float32)
    pixels[..., :3] = values[..., None]
    if alpha is not None:
        pixels[..., 3] = alpha
    image.pixels.foreach_set(pixels.reshape(-1))
    image.pack()
    return image


def _link_image(material, image, input_name, output="Color"):
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    tree.links.new(node.outputs[output], bsdf.inputs[input_name])
    return node


def _relative_change(other, tandem):
    """Per pixel, how far `other` lies from `tandem`, relative to it."""
    return np.abs(other - tandem).sum(axis=-1) / np.maximum(tandem.sum(axis=-1), 1e-3)


def _render_rgb(scene, tmp_path):
    return render_to_pixels(scene, tmp_path / "plain.exr")[..., :3].astype(np.float64)


def _change_from(scene, tmp_path, tandem):
    """Per pixel, how far the scene's render now (changed by the caller) lies from
    `tandem`, relative to it."""
    return _relative_change(_render_rgb(scene, tmp_path), tandem)


def _compare(tandem, cycles, label):
    means = tandem.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))
    relative = np.abs(tandem - cycles).sum(axis=-1) / np.maximum(cycles.sum(axis=-1), 1e-3)
    print(
        f"\n{label} vs Cycles: channel means off by {100 * np.abs(means - 1).max():.2f} %, per pixel "
        f"median {100 * np.median(relative):.2f} %, p95 {100 * np.percentile(relative, 95):.2f} %"
    )
    return means, relative


def test_roughness_and_metallic_textures_match_cycles(tmp_path):
    """An orange plane whose Metallic ramps from 0 to 1 across it and whose Roughness
    ramps from 0.15 to 0.9 along it (float Non-Color images), under a point light: the
    highlight's width and the metal's share follow the images as in Cycles."""
    scene = _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    for link in list(bsdf.inputs["Base Color"].links):
        material.node_tree.links.remove(link)
    bsdf.inputs["Base Color"].default_value = (0.9, 0.45, 0.15, 1.0)
    bsdf.distribution = "GGX"
    ramp = np.linspace(0.0, 1.0, 16, dtype=np.float32)
    _link_image(material, _factor_image("Metal ramp", np.tile(ramp, (4, 1))), "Metallic")
    rough = np.linspace(0.15, 0.9, 16, dtype=np.float32)
    _link_image(material, _factor_image("Rough ramp", np.tile(rough[:, None], (1, 4))), "Roughness")
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, "roughness + metallic textures")
    assert np.abs(means - 1).max() < 0.02, means
    assert np.median(relative) < 0.03 and np.percentile(relative, 95) < 0.08
    # The images matter: with their mean values as constants the plane renders otherwise.
    for link in list(bsdf.inputs["Metallic"].links) + list(bsdf.inputs["Roughness"].links):
        material.node_tree.links.remove(link)
    bsdf.inputs["Metallic"].default_value = 0.5
    bsdf.inputs["Roughness"].default_value = 0.525
    scene.render.engine = "TANDEM"
    constant = render_to_pixels(scene, tmp_path / "constant.exr")[..., :3].astype(np.float64)
    changed = np.abs(constant - tandem).sum(axis=-1) / np.maximum(tandem.sum(axis=-1), 1e-3)
    assert np.median(changed) > 0.1


def test_ior_and_specular_level_textures_match_cycles(tmp_path):
    """A dark glossy plastic whose Specular IOR Level ramps from 0 to 1 across it and whose
    IOR ramps from 1.2 to 2.4 along it (float Non-Color images), under a point light: the
    highlight's strength follows both as in Cycles."""
    scene = _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    for link in list(bsdf.inputs["Base Color"].links):
        material.node_tree.links.remove(link)
    bsdf.inputs["Base Color"].default_value = (0.05, 0.08, 0.12, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.3
    bsdf.distribution = "GGX"
    level = np.linspace(0.0, 1.0, 16, dtype=np.float32)
    _link_image(material, _factor_image("Level ramp", np.tile(level, (4, 1))), "Specular IOR Level")
    ior = np.linspace(1.2, 2.4, 16, dtype=np.float32)
    _link_image(material, _factor_image("IOR ramp", np.tile(ior[:, None], (1, 4))), "IOR")
    bpy.data.objects["Light"].location = (0.5, -0.3, 2.0)
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, "IOR + specular level textures")
    assert np.abs(means - 1).max() < 0.02, means
    assert np.median(relative) < 0.03
    # The images matter: with mid values as constants the plane renders otherwise.
    for link in list(bsdf.inputs["IOR"].links) + list(bsdf.inputs["Specular IOR Level"].links):
        material.node_tree.links.remove(link)
    bsdf.inputs["IOR"].default_value = 1.8
    bsdf.inputs["Specular IOR Level"].default_value = 0.5
    scene.render.engine = "TANDEM"
    constant = render_to_pixels(scene, tmp_path / "constant.exr")[..., :3].astype(np.float64)
    changed = np.abs(constant - tandem).sum(axis=-1) / np.maximum(tandem.sum(axis=-1), 1e-3)
    assert np.median(changed) > 0.03


@pytest.mark.parametrize("shader", ["principled", "emission"])
def test_emission_strength_texture_matches_cycles(tmp_path, rng, shader):
    """A plane whose Emission Strength comes from a float image (times a constant orange
    Color), seen by the camera over a black world: as in Cycles."""
    scene = _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    for link in list(bsdf.inputs["Base Color"].links):
        tree.links.remove(link)
    strengths = rng.uniform(0.5, 4.0, (5, 6)).astype(np.float32)
    image = _factor_image("Strengths", strengths)
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    if shader == "emission":
        emission = tree.nodes.new("ShaderNodeEmission")
        emission.inputs["Color"].default_value = (1.0, 0.5, 0.2, 1.0)
        tree.links.new(node.outputs["Color"], emission.inputs["Strength"])
        output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
        tree.links.new(emission.outputs["Emission"], output.inputs["Surface"])
    else:
        bsdf.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        bsdf.inputs["Emission Color"].default_value = (1.0, 0.5, 0.2, 1.0)
        tree.links.new(node.outputs["Color"], bsdf.inputs["Emission Strength"])
    bpy.data.objects["Light"].data.energy = 0.0
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, f"emission strength texture ({shader})")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.01
    assert tandem.std(axis=(0, 1)).max() > 0.2 * tandem.mean()


def test_a_transmission_texture_is_exported_as_a_factor_texture():
    """An image on the Transmission Weight reaches the renderer as the material's
    transmission texture (its values replace the constant at each hit, as for Roughness)."""
    from addon.export import export_scene

    _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    _link_image(
        material, _factor_image("Glassy", np.linspace(0.0, 1.0, 8, dtype=np.float32)[None, :]), "Transmission Weight"
    )
    exported = export_scene(bpy.context.evaluated_depsgraph_get(), SIZE, SIZE)
    arrays = exported.materials.arrays()
    index = exported.materials.names.index("Textured")
    transmission = arrays["factor_textures"]["transmission"][index]
    assert transmission >= 0 and arrays["textures"][transmission]["pixels"].shape == (1, 8, 3)
    assert not [w for w in exported.warnings if "Transmission" in w]


def test_alpha_from_an_image_s_alpha_output_matches_cycles(tmp_path):
    """A white sheet above the textured plane takes its Alpha from an RGBA image's Alpha
    output (a ramp from 0 to 1, the colour channels elsewhere): the plane shows through
    by 1 - alpha, and the sheet's shadow on it is transparent alike, as in Cycles."""
    scene = _textured_plane(_float_image(np.random.default_rng(5), 6, 6))
    sheet = blender_scenes._principled("Sheet", (0.9, 0.9, 0.9))
    blender_scenes._add_mesh_object(
        "Sheet", [(-1.5, -1.5, 0.8), (1.5, -1.5, 0.8), (1.5, 1.5, 0.8), (-1.5, 1.5, 0.8)], [(0, 1, 2, 3)], sheet
    )
    obj = bpy.data.objects["Sheet"]
    uv = obj.data.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32).reshape(-1))
    ramp = np.tile(np.linspace(0.0, 1.0, 8, dtype=np.float32), (8, 1))
    _link_image(sheet, _factor_image("Veil", np.full((8, 8), 0.3, np.float32), alpha=ramp), "Alpha", "Alpha")
    tandem = render_to_pixels(scene, tmp_path / "tandem.exr")[..., :3].astype(np.float64)
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    assert not warnings
    use_cycles(scene, SAMPLES, max_bounces=8, transparent_bounces=8)
    cycles = render_to_pixels(scene, tmp_path / "cycles.exr")[..., :3].astype(np.float64)
    means, relative = _compare(tandem, cycles, "alpha texture")
    assert np.abs(means - 1).max() < 0.02, means
    assert np.median(relative) < 0.03 and np.percentile(relative, 95) < 0.08
    # Across the sheet (pixels 6 to 42 of 48) the plane below shows where its alpha is low
    # (left) and the sheet, nearer the light and brighter, where it is high (right).
    band = tandem[12:36]
    assert band[:, 32:40].mean() > 1.5 * band[:, 8:16].mean()


def _rgba_image(float_buffer, alpha):
    """A maker of a 4 x 4 RGBA image (float linear or 8-bit sRGB) of one orange colour and
    the given alpha."""

    def make():
        image = bpy.data.images.new("RGBA", 4, 4, float_buffer=float_buffer, alpha=True)
        pixels = np.ones((4, 4, 4), np.float32)
        pixels[..., :3] = (0.8, 0.4, 0.2)
        pixels[..., 3] = alpha
        image.pixels.foreach_set(pixels.reshape(-1))
        image.pack()
        return image

    return make


@pytest.mark.parametrize(
    "alpha_used",
    # Cycles keeps 8-bit images premultiplied in 8 bits, which rounds the dark channels
    # (measured: 0.8 % red, 3.6 % blue at alpha 0.5, either way).
    [False, True],
)
def test_colour_of_an_image_with_alpha_is_associated_as_cycles_does(tmp_path, alpha_used):
    """Cycles gives an 8-bit image's Color premultiplied by its alpha (Blender's buffer holds
    it straight) unless the node's Alpha output is used, then divided by it again; here the
    Alpha output feeds the BSDF's Alpha, over a black world. Read straight with the Alpha
    output unused it was 4.5x too bright. (Float images are read as their buffer holds
    them: Cycles 5.0 and 5.1 differ on those, textures.py.)"""
    scene = _textured_plane(_rgba_image(False, 0.5))
    if alpha_used:
        material = bpy.data.materials["Textured"]
        node = next(n for n in material.node_tree.nodes if n.type == "TEX_IMAGE")
        bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        material.node_tree.links.new(node.outputs["Alpha"], bsdf.inputs["Alpha"])
    tandem = render_to_pixels(scene, tmp_path / "tandem.exr")[..., :3].astype(np.float64)
    use_cycles(scene, SAMPLES, max_bounces=8, transparent_bounces=8)
    cycles = render_to_pixels(scene, tmp_path / "cycles.exr")[..., :3].astype(np.float64)
    means = tandem.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))
    print(f"\n8-bit RGBA image (Alpha used {alpha_used}) vs Cycles: means {means}")
    assert np.abs(means - 1).max() < 0.05, means


def _normal_map_image(size=16):
    """A float Non-Color image of tangent-space normals: ripples along u and v."""
    u, v = np.meshgrid((np.arange(size) + 0.5) / size, (np.arange(size) + 0.5) / size, indexing="xy")
    n = np.stack([0.5 * np.sin(2 * np.pi * u), 0.35 * np.cos(2 * np.pi * v), np.ones_like(u)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    image = bpy.data.images.new("Ripples", size, size, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    pixels = np.ones((size, size, 4), np.float32)
    pixels[..., :3] = (n + 1.0) / 2.0
    image.pixels.foreach_set(pixels.reshape(-1))
    image.pack()
    return image


@pytest.mark.parametrize(
    ("label", "rotation", "scale", "metallic", "strength"),
    [
        ("diffuse", 0.0, (1.0, 1.0, 1.0), 0.0, 1.0),
        ("turned and scaled", 35.0, (1.3, 1.3, 1.3), 0.0, 0.7),
        ("mirrored", 20.0, (-1.0, 1.0, 1.0), 0.0, 1.0),
        # Stretched along the tangent: Cycles turns the mixed normal by the object's inverse
        # transpose, which halves the map's slope along x (the frame is exported so).
        ("stretched", 0.0, (2.0, 1.0, 1.0), 0.0, 1.0),
        ("rough metal", 0.0, (1.0, 1.0, 1.0), 1.0, 1.0),
    ],
)
def test_tangent_space_normal_map_matches_cycles(tmp_path, label, rotation, scale, metallic, strength):
    """A plane whose Normal comes from a Normal Map node (tangent space, Strength as given)
    reading a float Non-Color image of ripples, under a point light off to the side: the
    shading follows the ripples as in Cycles, also on an object turned about z and scaled
    uniformly, on a mirrored one, and on rough metal (whose lobe also takes Bump Map
    Correction)."""
    import math

    scene = _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    for link in list(bsdf.inputs["Base Color"].links):
        tree.links.remove(link)
    bsdf.inputs["Metallic"].default_value = metallic
    bsdf.inputs["Roughness"].default_value = 0.4
    bsdf.distribution = "GGX"
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = _normal_map_image()
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    normal_map.space = "TANGENT"
    normal_map.inputs["Strength"].default_value = strength
    tree.links.new(node.outputs["Color"], normal_map.inputs["Color"])
    tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    plane = bpy.data.objects["Plane"]
    plane.rotation_euler = (0.0, 0.0, math.radians(rotation))
    plane.scale = scale
    bpy.data.objects["Light"].location = (2.5, -1.5, 2.0)
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, f"normal map, {label}")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.02 and np.percentile(relative, 95) < 0.06
    # The map shows: without it the plane is far smoother.
    tree.links.remove(bsdf.inputs["Normal"].links[0])
    scene.render.engine = "TANDEM"
    changed = _change_from(scene, tmp_path, tandem)
    assert np.median(changed) > 0.05


def _height_image(size=64):
    """A float Non-Color image of heights: a smooth egg-crate, 3 by 2 bumps over the UVs."""
    u, v = np.meshgrid((np.arange(size) + 0.5) / size, (np.arange(size) + 0.5) / size, indexing="xy")
    height = 0.5 + 0.5 * np.sin(2 * np.pi * 3 * u) * np.sin(2 * np.pi * 2 * v)
    image = bpy.data.images.new("Egg crate", size, size, float_buffer=True)
    image.colorspace_settings.name = "Non-Color"
    pixels = np.ones((size, size, 4), np.float32)
    pixels[..., :3] = height[..., None]
    image.pixels.foreach_set(pixels.reshape(-1))
    image.pack()
    return image


@pytest.mark.parametrize(
    ("label", "invert", "strength", "metallic", "over_normal_map", "scale", "flipped"),
    [
        ("diffuse", False, 1.0, 0.0, False, (1.0, 1.0, 1.0), False),
        ("inverted, strength 0.6", True, 0.6, 0.0, False, (1.0, 1.0, 1.0), False),
        ("rough metal", False, 1.0, 1.0, False, (1.0, 1.0, 1.0), False),
        ("over a normal map", False, 1.0, 0.0, True, (1.0, 1.0, 1.0), False),
        ("stretched", False, 1.0, 0.0, False, (1.6, 0.8, 1.0), False),
        ("back face", False, 1.0, 0.0, False, (1.0, 1.0, 1.0), True),
    ],
)
def test_bump_node_matches_cycles(tmp_path, label, invert, strength, metallic, over_normal_map, scale, flipped):
    """A plane whose Normal comes from a Bump node reading a float height image (Distance
    0.08 m), under a point light off to the side: the shading follows the bumps' slopes as
    in Cycles, inverted, at part strength, on rough metal, over a normal map, on a plane
    stretched unevenly (the slope per metre changes, the heights per UV do not), and on
    its back face (turned over, seen from above). Measured: means within 0.06 %, rough
    metal 0.31 % (Cycles' forward differences a tenth of a pixel long bend the slope of
    curved heights; on a constant slope it agrees within 0.04 %)."""
    scene = _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    for link in list(bsdf.inputs["Base Color"].links):
        tree.links.remove(link)
    bsdf.inputs["Metallic"].default_value = metallic
    bsdf.inputs["Roughness"].default_value = 0.4
    bsdf.distribution = "GGX"
    image = tree.nodes.new("ShaderNodeTexImage")
    image.image = _height_image()
    bump = tree.nodes.new("ShaderNodeBump")
    bump.invert = invert
    bump.inputs["Strength"].default_value = strength
    bump.inputs["Distance"].default_value = 0.08
    tree.links.new(image.outputs["Color"], bump.inputs["Height"])
    tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    if over_normal_map:
        ripples = tree.nodes.new("ShaderNodeTexImage")
        ripples.image = _normal_map_image()
        normal_map = tree.nodes.new("ShaderNodeNormalMap")
        tree.links.new(ripples.outputs["Color"], normal_map.inputs["Color"])
        tree.links.new(normal_map.outputs["Normal"], bump.inputs["Normal"])
    bpy.data.objects["Plane"].scale = scale
    if flipped:
        bpy.data.objects["Plane"].rotation_euler = (np.pi, 0.0, 0.0)
    bpy.data.objects["Light"].location = (2.5, -1.5, 2.0)
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, f"bump, {label}")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.02 and np.percentile(relative, 95) < 0.06
    # The bumps show: without them the plane is far smoother.
    tree.links.remove(bsdf.inputs["Normal"].links[0])
    scene.render.engine = "TANDEM"
    changed = _change_from(scene, tmp_path, tandem)
    assert np.median(changed) > 0.05


def test_unsupported_normal_inputs_warn_and_render(tmp_path):
    """A Geometry node's normal or an object-space Normal Map on the Normal input is
    reported and left out (the surface's own normal); a normal map on an n-gon, which MikkTSpace cannot
    frame, is reported too; each render still completes."""
    scene = _textured_plane(lambda: bpy.data.images.new("Unused", 2, 2))
    material = bpy.data.materials["Textured"]
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")

    def warnings_with(source):
        for link in list(bsdf.inputs["Normal"].links):
            tree.links.remove(link)
        tree.links.new(source.outputs["Normal"], bsdf.inputs["Normal"])
        render_to_pixels(scene, tmp_path / "tandem.exr")
        assert session.LAST_STATS["samples"] == SAMPLES
        return [m for level, m in session.LAST_REPORTS if level == "WARNING"]

    geometry = tree.nodes.new("ShaderNodeNewGeometry")
    assert any("normal input from a 'Geometry' node" in w for w in warnings_with(geometry))
    image = tree.nodes.new("ShaderNodeTexImage")
    image.image = _normal_map_image()
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(image.outputs["Color"], normal_map.inputs["Color"])
    normal_map.space = "OBJECT"
    assert any("Normal Map in object space" in w for w in warnings_with(normal_map))
    normal_map.space = "TANGENT"
    assert not warnings_with(normal_map)
    # A pentagon: no tangents.
    pentagon = blender_scenes._add_mesh_object(
        "Pentagon",
        [(3 + np.cos(a), np.sin(a), 0.0) for a in np.linspace(0, 2 * np.pi, 6)[:-1]],
        [(0, 1, 2, 3, 4)],
        material,
    )
    pentagon.data.uv_layers.new(name="UVMap")
    assert any("no tangents for its normal map" in w for w in warnings_with(normal_map))


@pytest.mark.parametrize("shader", ["principled", "emission"])
def test_emission_color_texture_matches_cycles(tmp_path, rng, shader):
    """A sloped emitter whose Emission Color comes from a float image (Principled Emission
    Color times Strength 3, or an Emission shader's Color): seen by the camera, and lighting
    a white floor beside it through emitter samples drawn by the texture's largest value
    and weighed by the texel at each point, as Cycles' mesh light."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    floor = blender_scenes._principled("Floor", (0.8, 0.8, 0.8))
    blender_scenes._add_mesh_object("Floor", [(-2, -2, 0), (1, -2, 0), (1, 2, 0), (-2, 2, 0)], [(0, 1, 2, 3)], floor)
    if shader == "principled":
        material = blender_scenes._principled("Glow", (0.0, 0.0, 0.0))
        target = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        target.inputs["Emission Strength"].default_value = 3.0
        socket = target.inputs["Emission Color"]
    else:
        material = bpy.data.materials.new("Glow")
        if material.node_tree is None:
            material.use_nodes = True
        tree = material.node_tree
        tree.nodes.clear()
        output = tree.nodes.new("ShaderNodeOutputMaterial")
        target = tree.nodes.new("ShaderNodeEmission")
        target.inputs["Strength"].default_value = 3.0
        tree.links.new(target.outputs["Emission"], output.inputs["Surface"])
        socket = target.inputs["Color"]
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = _float_image(rng, 6, 4)()
    material.node_tree.links.new(node.outputs["Color"], socket)
    glow = blender_scenes._add_mesh_object(
        "Glow", [(1, -2, 0), (2, -2, 1), (2, 2, 1), (1, 2, 0)], [(0, 1, 2, 3)], material
    )
    uv = glow.data.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32).reshape(-1))
    _view_from_above(scene, 4 * SAMPLES)
    tandem = render_to_pixels(scene, tmp_path / "tandem.exr")[..., :3].astype(np.float64)
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    assert not warnings
    use_cycles(scene, 4 * SAMPLES)
    cycles = render_to_pixels(scene, tmp_path / "cycles.exr")[..., :3].astype(np.float64)
    # The emitter fills the image's right quarter (x > 1), seen directly: texel for texel.
    seen, floor = np.s_[:, 3 * SIZE // 4 + 1 :], np.s_[:, : 3 * SIZE // 4 - 1]
    _, relative = _compare(tandem[seen], cycles[seen], f"emission texture ({shader}), seen")
    assert np.median(relative) < 0.005 and np.percentile(relative, 95) < 0.02
    assert tandem[seen].std() > 0.1 * tandem[seen].mean()  # the texture shows
    # The floor it lights, by emitter samples: the means (per pixel, sampling noise).
    means, _ = _compare(tandem[floor], cycles[floor], f"emission texture ({shader}), lit floor")
    assert np.abs(means - 1).max() < 0.01, means
