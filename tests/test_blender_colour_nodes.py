"""Colour and math nodes between an Image Texture and the Principled BSDF (Mix, MixRGB,
Invert, Math, Brightness/Contrast, Separate Color, Clamp, Color Ramp), rendered by Tandem
and by Cycles in the same process, and the warnings for those Tandem does not read."""

import bpy
import numpy as np
import pytest
from blender_helpers import render_to_pixels
from test_blender_textures import _both, _change_from, _compare, _float_image, _textured_plane

import addon
from addon import session


@pytest.fixture(scope="module", autouse=True)
def engine_registered():
    addon.register()
    yield
    addon.unregister()


def _nodes():
    material = bpy.data.materials["Textured"]
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    image = next(n for n in tree.nodes if n.type == "TEX_IMAGE")
    for link in list(bsdf.inputs["Base Color"].links):
        tree.links.remove(link)
    return tree, bsdf, image


def _mix(tree, blend, factor=0.7, b=None, data_type="RGBA"):
    node = tree.nodes.new("ShaderNodeMix")
    node.data_type = data_type
    if data_type == "RGBA":
        node.blend_type = blend
    node.inputs["Factor"].default_value = factor
    if b is not None:
        next(s for s in node.inputs if s.identifier == "B_Color").default_value = (*b, 1.0)
    return node


def _socket(node, identifier, outputs=False):
    return next(s for s in (node.outputs if outputs else node.inputs) if s.identifier == identifier)


def _chain_base_colour(tree, bsdf, image):
    """Image -> Invert (0.8) -> Mix Multiply (0.7, orange) -> MixRGB Screen (0.4, blue,
    clamped) -> Brightness/Contrast -> Base Color."""
    invert = tree.nodes.new("ShaderNodeInvert")
    invert.inputs[0].default_value = 0.8
    tree.links.new(image.outputs["Color"], _socket(invert, "Color"))
    multiply = _mix(tree, "MULTIPLY", 0.7, (1.0, 0.6, 0.3))
    tree.links.new(invert.outputs["Color"], _socket(multiply, "A_Color"))
    screen = tree.nodes.new("ShaderNodeMixRGB")
    screen.blend_type = "SCREEN"
    screen.use_clamp = True
    screen.inputs[0].default_value = 0.4
    _socket(screen, "Color2").default_value = (0.1, 0.3, 0.9, 1.0)
    tree.links.new(_socket(multiply, "Result_Color", outputs=True), _socket(screen, "Color1"))
    contrast = tree.nodes.new("ShaderNodeBrightContrast")
    _socket(contrast, "Bright").default_value = 0.05
    _socket(contrast, "Contrast").default_value = 0.3
    tree.links.new(screen.outputs["Color"], _socket(contrast, "Color"))
    tree.links.new(contrast.outputs["Color"], bsdf.inputs["Base Color"])


def _chain_mask(tree, bsdf, image):
    """The image's luminance as the factor of a Mix between two colours, Linear Light on
    a third through a reroute."""
    mask = _mix(tree, "MIX", b=(0.1, 0.3, 0.9))
    _socket(mask, "A_Color").default_value = (0.9, 0.2, 0.1, 1.0)
    tree.links.new(image.outputs["Color"], _socket(mask, "Factor_Float"))
    light = _mix(tree, "LINEAR_LIGHT", 0.3)
    reroute = tree.nodes.new("NodeReroute")
    tree.links.new(_socket(mask, "Result_Color", outputs=True), reroute.inputs[0])
    tree.links.new(reroute.outputs[0], _socket(light, "B_Color"))
    _socket(light, "A_Color").default_value = (0.4, 0.4, 0.2, 1.0)
    tree.links.new(_socket(light, "Result_Color", outputs=True), bsdf.inputs["Base Color"])


def _chain_factors(tree, bsdf, image):
    """An orange metal-and-plastic plane: Roughness from the image's green channel through
    Math Multiply Add (clamped) and a Clamp; Metallic from its luminance through a Color
    Ramp of three stops; the Base Color a constant."""
    bsdf.inputs["Base Color"].default_value = (0.9, 0.45, 0.15, 1.0)
    bsdf.distribution = "GGX"
    separate = tree.nodes.new("ShaderNodeSeparateColor")
    tree.links.new(image.outputs["Color"], separate.inputs[0])
    madd = tree.nodes.new("ShaderNodeMath")
    madd.operation = "MULTIPLY_ADD"
    madd.use_clamp = True
    madd.inputs[1].default_value = 1.3
    madd.inputs[2].default_value = -0.1
    tree.links.new(separate.outputs["Green"], madd.inputs[0])
    clamp = tree.nodes.new("ShaderNodeClamp")
    clamp.inputs["Min"].default_value = 0.15
    clamp.inputs["Max"].default_value = 0.85
    tree.links.new(madd.outputs[0], clamp.inputs["Value"])
    tree.links.new(clamp.outputs[0], bsdf.inputs["Roughness"])
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    stops = ramp.color_ramp.elements
    stops[0].position, stops[0].color = 0.25, (0.0, 0.0, 0.0, 1.0)
    stops[1].position, stops[1].color = 0.8, (1.0, 1.0, 1.0, 1.0)
    middle = stops.new(0.5)
    middle.color = (0.2, 0.2, 0.2, 1.0)
    tree.links.new(image.outputs["Color"], _socket(ramp, "Fac"))
    tree.links.new(ramp.outputs["Color"], bsdf.inputs["Metallic"])


CHAINS = {"base colour": _chain_base_colour, "mask": _chain_mask, "factors": _chain_factors}


@pytest.mark.parametrize("chain", list(CHAINS))
def test_colour_and_math_nodes_after_an_image_match_cycles(tmp_path, rng, chain):
    scene = _textured_plane(_float_image(rng, 6, 5))
    tree, bsdf, image = _nodes()
    CHAINS[chain](tree, bsdf, image)
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, f"colour nodes ({chain})")
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.03 and np.percentile(relative, 95) < 0.1
    # The nodes matter: the image straight on the Base Color renders otherwise.
    scene.render.engine = "TANDEM"
    for link in [link for link in tree.links if link.to_node == bsdf]:
        tree.links.remove(link)
    tree.links.new(image.outputs["Color"], bsdf.inputs["Base Color"])
    changed = _change_from(scene, tmp_path, tandem)
    assert np.median(changed) > 0.1


def _mix_on(blend, side, b=(0.6, 0.0, 1.5)):
    """A colour Mix of `blend` at 0.6 with the image on `side` ('A' or 'B') and `b` (a
    zero channel, for Divide) or a grey on the other."""

    def build(tree, colour):
        node = _mix(tree, blend, 0.6)
        other = "B" if side == "A" else "A"
        _socket(node, f"{other}_Color").default_value = (*b, 1.0) if other == "B" else (0.3, 0.5, 0.7, 1.0)
        tree.links.new(colour, _socket(node, f"{side}_Color"))
        return _socket(node, "Result_Color", outputs=True)

    return build


def _float_mix(tree, colour):
    node = _mix(tree, "MIX", 0.35, data_type="FLOAT")
    _socket(node, "B_Float").default_value = 0.9
    tree.links.new(colour, _socket(node, "A_Float"))
    return _socket(node, "Result_Float", outputs=True)


def _math_on(operation, position, constant=0.4):
    def build(tree, colour):
        node = tree.nodes.new("ShaderNodeMath")
        node.operation = operation
        for i in range(3):
            node.inputs[i].default_value = constant
        tree.links.new(colour, node.inputs[position])
        return node.outputs[0]

    return build


def _invert_by(tree, colour):
    node = tree.nodes.new("ShaderNodeInvert")
    _socket(node, "Color").default_value = (0.9, 0.5, 0.1, 1.0)
    tree.links.new(colour, _socket(node, "Fac"))
    return node.outputs["Color"]


def _clamp_range(tree, colour):
    node = tree.nodes.new("ShaderNodeClamp")
    node.clamp_type = "RANGE"
    node.inputs["Min"].default_value = 0.7
    node.inputs["Max"].default_value = 0.3
    tree.links.new(colour, node.inputs["Value"])
    return node.outputs[0]


def _muted_invert(tree, colour):
    node = tree.nodes.new("ShaderNodeInvert")
    node.mute = True  # passes its Color through, as Cycles does
    tree.links.new(colour, _socket(node, "Color"))
    return node.outputs["Color"]


def _ramp_alpha(tree, colour):
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    stops = ramp.color_ramp.elements
    stops[0].position, stops[0].color = 0.2, (1.0, 0.5, 0.0, 0.1)
    stops[1].position, stops[1].color = 0.9, (0.0, 0.5, 1.0, 0.9)
    tree.links.new(colour, _socket(ramp, "Fac"))
    return ramp.outputs["Alpha"]


SINGLE_NODES = {
    "Mix Add (B)": _mix_on("ADD", "B"),
    "Mix Subtract (B)": _mix_on("SUBTRACT", "B"),
    "Mix Divide (A, by a zero channel)": _mix_on("DIVIDE", "A"),
    "Mix Screen (B)": _mix_on("SCREEN", "B"),
    "Mix on floats": _float_mix,
    "Math Divide": _math_on("DIVIDE", 0),
    "Math Subtract (second)": _math_on("SUBTRACT", 1, 0.9),
    "Invert by its factor": _invert_by,
    "Clamp Range (Min above Max)": _clamp_range,
    "Math Multiply Add (addend)": _math_on("MULTIPLY_ADD", 2, 0.7),
    "a muted Invert": _muted_invert,
    "Color Ramp Alpha": _ramp_alpha,
}


@pytest.mark.parametrize("label", list(SINGLE_NODES))
def test_each_affine_node_matches_cycles(tmp_path, rng, label):
    """One node between the image and the Base Color, for the blends, operations and
    inputs the chains above do not take."""
    scene = _textured_plane(_float_image(rng, 6, 5))
    tree, bsdf, image = _nodes()
    tree.links.new(SINGLE_NODES[label](tree, image.outputs["Color"]), bsdf.inputs["Base Color"])
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, relative = _compare(tandem, cycles, label)
    assert np.abs(means - 1).max() < 0.01, means
    assert np.median(relative) < 0.03


def test_a_constant_colour_ramp_steps_where_cycles_table_does(tmp_path):
    """A Constant ramp stepping from black to white at Fac 0.4995 over an image of 0.501:
    Cycles reads its table of 257 entries at i / 256, whose entry below 0.501 (0.5) is
    past the step: white (a 256-entry table at i / 255 would read 0.498, black)."""

    def grey_image():
        image = bpy.data.images.new("Grey", 4, 4, float_buffer=True)
        image.colorspace_settings.name = "Non-Color"
        pixels = np.ones((4, 4, 4), np.float32)
        pixels[..., :3] = 0.501
        image.pixels.foreach_set(pixels.reshape(-1))
        image.pack()
        return image

    scene = _textured_plane(grey_image)
    tree, bsdf, image = _nodes()
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.interpolation = "CONSTANT"
    stops = ramp.color_ramp.elements
    stops[0].position, stops[0].color = 0.0, (0.0, 0.0, 0.0, 1.0)
    stops[1].position, stops[1].color = 0.4995, (1.0, 1.0, 1.0, 1.0)
    tree.links.new(image.outputs["Color"], _socket(ramp, "Fac"))
    tree.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    tandem, cycles, warnings = _both(scene, tmp_path)
    assert not warnings
    means, _ = _compare(tandem, cycles, "Constant Color Ramp")
    assert cycles.mean() > 0.1  # the white side
    assert np.abs(means - 1).max() < 0.01, means


def test_a_divide_by_a_denormal_renders(tmp_path, rng):
    """Math Divide by 1e-40 into the Roughness: a slope past float, kept at float's largest
    (the roughness then clamps to 1, as in Cycles) rather than refused."""
    scene = _textured_plane(_float_image(rng, 4, 4))
    tree, bsdf, image = _nodes()
    divide = _math_on("DIVIDE", 0, 1e-40)(tree, image.outputs["Color"])
    tree.links.new(divide, bsdf.inputs["Roughness"])
    render_to_pixels(scene, tmp_path / "tandem.exr")
    assert not [m for level, m in session.LAST_REPORTS if level == "ERROR"]
    assert session.LAST_STATS["samples"] == 32


def test_colour_nodes_tandem_does_not_read_warn_and_use_the_input_s_value(tmp_path, rng):
    """A Hue/Saturation node, a Mix of two images and a Mix Overlay: each leaves its input
    at its unlinked value with one warning naming the node."""
    scene = _textured_plane(_float_image(rng, 4, 4))
    tree, bsdf, image = _nodes()
    hue = tree.nodes.new("ShaderNodeHueSaturation")
    tree.links.new(image.outputs["Color"], _socket(hue, "Color"))
    tree.links.new(hue.outputs["Color"], bsdf.inputs["Base Color"])
    two = _mix(tree, "MIX")
    tree.links.new(image.outputs["Color"], _socket(two, "A_Color"))
    tree.links.new(image.outputs["Color"], _socket(two, "B_Color"))
    tree.links.new(_socket(two, "Result_Color", outputs=True), bsdf.inputs["Roughness"])
    overlay = _mix(tree, "OVERLAY")
    tree.links.new(image.outputs["Color"], _socket(overlay, "A_Color"))
    tree.links.new(_socket(overlay, "Result_Color", outputs=True), bsdf.inputs["Metallic"])
    render_to_pixels(scene, tmp_path / "tandem.exr")
    warnings = [m for level, m in session.LAST_REPORTS if level == "WARNING"]
    for name, node in (("Base Color", hue), ("Roughness", two), ("Metallic", overlay)):
        assert sum(f"{name} comes from a '{node.name}' node" in w for w in warnings) == 1, warnings
