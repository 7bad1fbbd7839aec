"""Colour and math nodes between an Image Texture and the input it drives, as the steps
RenderJob's texture `ops` apply to each looked-up value (native/src/render/texture_ops.h).

Each node Tandem reads has one linked input on the way to the image and its others
unlinked, and is then, as Cycles computes it (svm_color_util.h, svm_math_util.h,
svm_ramp_util.h), an affine map of that input, clamped where the node clamps, or for the
Color Ramp its 257-entry table: Mix (Mix, Add, Multiply, Subtract, Screen, Divide, Linear
Light on colours; Mix on floats), the legacy MixRGB, Invert, Math (Add, Subtract,
Multiply, Divide, Multiply Add), Brightness/Contrast, Separate Color (RGB), Clamp and
Color Ramp. A colour entering a float socket becomes its luminance (a "grey" step), as
Cycles converts it. The affine maps are taken from the node's formula itself, evaluated at
0 and 1 in float64: each formula here is affine in the input the chain comes through.
"""

import numpy as np

# Cycles' RAMP_TABLE_SIZE: the Color Ramp is evaluated at RAMP_TABLE_SIZE + 1 evenly
# spaced Fac values, i / RAMP_TABLE_SIZE (colorramp_to_array, through ColorRamp.evaluate),
# and read between them.
RAMP_TABLE_SIZE = 256
# Affine coefficients are kept within float (a Divide by a denormal, an extreme
# Brightness/Contrast): saturated there they stay monotone, and the renderer's values
# past float become 0 as Cycles' inf would make them useless anyway.
FLOAT_MAX = float(np.finfo(np.float32).max)
# Longest chain of nodes followed from an input back to its image (node trees have no
# cycles; this only bounds the walk).
MAX_CHAIN_NODES = 64
ONE = np.ones(3)
# The texture nodes a chain of colour nodes starts from (textures.py reads each).
TEXTURE_NODES = ("TEX_IMAGE", "TEX_CHECKER", "TEX_NOISE", "TEX_GRADIENT", "TEX_VORONOI", "TEX_WAVE", "TEX_BRICK")


class UnsupportedNodeError(Exception):
    """A node (or a use of one) that is not an affine step: the input's value is used."""


def _mix_colour(blend, t, a, b, through):
    """Cycles' svm_mix for `blend`, with `through` ('A', 'B' or 'Factor') the operand it is
    affine in; raises UnsupportedNodeError for a blend that is not affine in it."""
    if blend == "MIX":
        return a + t * (b - a)
    if blend == "ADD":
        return a + t * b
    if blend == "MULTIPLY":
        return a + t * (a * b - a)
    if blend == "SUBTRACT":
        return a - t * b
    if blend == "SCREEN":
        return ONE - ((1.0 - t) * ONE + t * (ONE - b)) * (ONE - a)
    if blend == "DIVIDE" and through != "B":
        safe = np.where(b != 0.0, b, 1.0)
        return np.where(b != 0.0, (1.0 - t) * a + t * a / safe, a)
    if blend == "LINEAR_LIGHT":
        return a + t * (2.0 * b - ONE)
    raise UnsupportedNodeError(f"a '{blend.replace('_', ' ').title()}' blend")


def _math(operation, x, y, z):
    """Cycles' svm_math for the operations affine in each operand (Divide: in the dividend)."""
    if operation == "ADD":
        return x + y
    if operation == "SUBTRACT":
        return x - y
    if operation == "MULTIPLY":
        return x * y
    if operation == "DIVIDE":
        return np.where(y != 0.0, x / np.where(y != 0.0, y, 1.0), 0.0)
    if operation == "MULTIPLY_ADD":
        return x * y + z
    raise UnsupportedNodeError(f"a Math '{operation.replace('_', ' ').title()}'")


def _affine_step(evaluate, colour_input, low=None, high=None):
    """The affine step of `evaluate(x)` (a (3,) function of the chain's value): from a
    colour input per channel (the nodes here act channel by channel), from a float one
    (grey, channel 0) by its slope."""
    at_zero = np.asarray(evaluate(np.zeros(3)), np.float64) * ONE
    at_one = np.asarray(evaluate(ONE), np.float64) * ONE
    matrix = np.zeros((3, 3))
    if colour_input:
        matrix[np.arange(3), np.arange(3)] = at_one - at_zero
    else:
        matrix[:, 0] = at_one - at_zero
    step = {
        "kind": "affine",
        "matrix": np.clip(np.nan_to_num(matrix), -FLOAT_MAX, FLOAT_MAX),
        "offset": np.clip(np.nan_to_num(at_zero), -FLOAT_MAX, FLOAT_MAX),
    }
    if low is not None:
        step["low"] = low
    if high is not None:
        step["high"] = high
    return step


def _clamp_step(low, high):
    return {"kind": "affine", "matrix": np.eye(3), "offset": np.zeros(3), "low": low, "high": high}


def _input(node, identifier):
    """A node's input by its identifier (stable where Blender renames the label: Fac shows
    as Factor since 4.0)."""
    return next(s for s in node.inputs if s.identifier == identifier)


def _value(socket):
    value = socket.default_value
    return np.array(value[:3], np.float64) if hasattr(value, "__len__") else float(value)


class _Walk:
    """Where the chain goes on at one node: the input socket, whether that input is a
    colour (else a float), and the steps the node applies to it, in order."""

    def __init__(self, socket, colour_input, steps):
        self.socket, self.colour_input, self.steps = socket, colour_input, steps


def _linked(node, sockets):
    """The one socket of `sockets` that is linked (the chain's way on), or UnsupportedNodeError."""
    linked = [s for s in sockets if incoming(s) is not None]
    if len(linked) != 1:
        raise UnsupportedNodeError("more than one linked input" if linked else "no linked input")
    return linked[0]


def _mix(node):
    data_type = node.data_type
    if data_type not in ("RGBA", "FLOAT"):
        raise UnsupportedNodeError(f"a {data_type.title()} Mix")
    suffix = "Color" if data_type == "RGBA" else "Float"
    sockets = {s.identifier: s for s in node.inputs}
    factor, a, b = sockets["Factor_Float"], sockets[f"A_{suffix}"], sockets[f"B_{suffix}"]
    blend = node.blend_type if data_type == "RGBA" else "MIX"
    clamp_result = (0.0, 1.0) if data_type == "RGBA" and node.clamp_result else (None, None)
    return _blend(node, factor, a, b, blend, node.clamp_factor, clamp_result, data_type == "RGBA")


def _mix_rgb(node):
    clamp_result = (0.0, 1.0) if node.use_clamp else (None, None)
    # The legacy node's factor is always clamped (svm_mix_clamped_factor).
    return _blend(
        node,
        _input(node, "Fac"),
        _input(node, "Color1"),
        _input(node, "Color2"),
        node.blend_type,
        True,
        clamp_result,
        True,
    )


def _blend(node, factor, a, b, blend, clamp_factor, clamp_result, colours):
    socket = _linked(node, (factor, a, b))
    through = "Factor" if socket == factor else ("A" if socket == a else "B")
    t = None if through == "Factor" else _value(factor)
    if t is not None and clamp_factor:
        t = min(max(t, 0.0), 1.0)
    a_value = None if through == "A" else _value(a) * ONE
    b_value = None if through == "B" else _value(b) * ONE

    def evaluate(x):
        return _mix_colour(
            blend,
            x[0] if through == "Factor" else t,
            x if through == "A" else a_value,
            x if through == "B" else b_value,
            through,
        )

    steps = [_clamp_step(0.0, 1.0)] if through == "Factor" and clamp_factor else []
    steps.append(_affine_step(evaluate, colours and through != "Factor", *clamp_result))
    return _Walk(socket, colours and through != "Factor", steps)


def _math_node(node):
    operation = node.operation
    inputs = [s for s in node.inputs[:3] if s.enabled]
    socket = _linked(node, inputs)
    position = list(node.inputs).index(socket)
    if operation == "DIVIDE" and position == 1:
        raise UnsupportedNodeError("a Math 'Divide' by it")
    values = [_value(s) for s in node.inputs[:3]]

    def evaluate(x):
        operands = [x[0] if i == position else values[i] for i in range(3)]
        return _math(operation, *operands)

    clamp = (0.0, 1.0) if node.use_clamp else (None, None)
    return _Walk(socket, False, [_affine_step(evaluate, False, *clamp)])


def _invert(node):
    fac, colour = _input(node, "Fac"), _input(node, "Color")
    socket = _linked(node, (fac, colour))
    if socket == colour:
        f = _value(fac)
        return _Walk(socket, True, [_affine_step(lambda x: x + f * (ONE - 2.0 * x), True)])
    c = _value(colour) * ONE
    return _Walk(socket, False, [_affine_step(lambda x: c + x[0] * (ONE - 2.0 * c), False)])


def _bright_contrast(node):
    socket = _linked(node, (_input(node, "Color"), _input(node, "Bright"), _input(node, "Contrast")))
    if socket != _input(node, "Color"):
        raise UnsupportedNodeError("its Bright or Contrast linked")
    bright, contrast = _value(_input(node, "Bright")), _value(_input(node, "Contrast"))
    return _Walk(socket, True, [_affine_step(lambda x: (1.0 + contrast) * x + (bright - 0.5 * contrast), True, 0.0)])


def _separate(node, output_name):
    if node.type == "SEPARATE_COLOR" and node.mode != "RGB":
        raise UnsupportedNodeError(f"a Separate Color in {node.mode}")
    channel = {"Red": 0, "R": 0, "Green": 1, "G": 1, "Blue": 2, "B": 2}[output_name]
    matrix = np.zeros((3, 3))
    matrix[:, channel] = 1.0
    socket = node.inputs[0]
    if incoming(socket) is None:
        raise UnsupportedNodeError("no linked input")
    return _Walk(socket, True, [{"kind": "affine", "matrix": matrix, "offset": np.zeros(3)}])


def _clamp(node):
    socket = _linked(node, (_input(node, "Value"), _input(node, "Min"), _input(node, "Max")))
    if socket != _input(node, "Value"):
        raise UnsupportedNodeError("its Min or Max linked")
    low, high = _value(_input(node, "Min")), _value(_input(node, "Max"))
    if low > high and node.clamp_type == "RANGE":
        low, high = high, low
    if low > high:  # Min/Max with Min above Max: min(max(x, Min), Max) is Max everywhere
        return _Walk(socket, False, [{"kind": "affine", "matrix": np.zeros((3, 3)), "offset": np.full(3, high)}])
    return _Walk(socket, False, [_clamp_step(low, high)])


def _colour_ramp(node, output_name):
    socket = _input(node, "Fac")
    if incoming(socket) is None:
        raise UnsupportedNodeError("no linked input")
    ramp = node.color_ramp
    table = np.array([ramp.evaluate(i / RAMP_TABLE_SIZE) for i in range(RAMP_TABLE_SIZE + 1)], np.float64)
    values = table[:, :3] if output_name == "Color" else np.repeat(table[:, 3:4], 3, axis=1)
    step = {"kind": "ramp", "table": values, "interpolate": ramp.interpolation != "CONSTANT"}
    return _Walk(socket, False, [step])


def _muted(node, output):
    """A muted node passes the input its internal link joins to `output` on unchanged."""
    through = next((internal for internal in node.internal_links if internal.to_socket == output), None)
    if through is None or incoming(through.from_socket) is None:
        raise UnsupportedNodeError("a muted node with nothing passed through")
    return _Walk(through.from_socket, through.from_socket.type != "VALUE", [])


def _step_through(node, output_name):
    """The _Walk at `node` reached through its output `output_name`, or UnsupportedNodeError."""
    kind = node.type
    if kind == "MIX":
        return _mix(node)
    if kind == "MIX_RGB":
        return _mix_rgb(node)
    if kind == "MATH":
        return _math_node(node)
    if kind == "INVERT":
        return _invert(node)
    if kind == "BRIGHTCONTRAST":
        return _bright_contrast(node)
    if kind in ("SEPARATE_COLOR", "SEPRGB"):
        return _separate(node, output_name)
    if kind == "CLAMP":
        return _clamp(node)
    if kind == "VALTORGB":
        return _colour_ramp(node, output_name)
    raise UnsupportedNodeError("not a colour or math node Tandem reads")


def _output_is_colour(node, output_name):
    """Whether `node`'s output `output_name` is a colour (else a float)."""
    if node.type in ("MATH", "CLAMP", "SEPARATE_COLOR", "SEPRGB"):
        return False
    if node.type == "MIX":
        return node.data_type == "RGBA"
    if node.type in ("VALTORGB", *TEXTURE_NODES):
        return output_name == "Color"  # Fac, Alpha, a Voronoi's Distance: floats
    return True


def incoming(socket):
    """The link into `socket` from a node that is not a reroute (followed through), or
    None when it is unlinked or its link muted."""
    for _ in range(MAX_CHAIN_NODES):
        if not socket.is_linked or socket.links[0].is_muted:
            return None
        link = socket.links[0]
        if link.from_node.type != "REROUTE":
            return link
        socket = link.from_node.inputs[0]
    return None


def image_chain(link):
    """(the link out of the texture node (TEXTURE_NODES), the texture ops in the order they apply)
    for the link into an input, through the colour and math nodes Tandem reads (and
    reroutes, and muted nodes, which pass their input on); or (the link out of the first
    node it cannot read, None)."""
    steps = []  # from the input back toward the image: each node's steps, then a conversion into it
    for _ in range(MAX_CHAIN_NODES):  # past that, as a node Tandem cannot read
        node = link.from_node
        if node.type in TEXTURE_NODES and not node.mute:
            ops = [step for node_steps in reversed(steps) for step in node_steps]
            return link, ops
        if node.type == "REROUTE":
            upstream = incoming(node.inputs[0])
            if upstream is None:
                return link, None
            link = upstream
            continue
        try:
            walk = _muted(node, link.from_socket) if node.mute else _step_through(node, link.from_socket.identifier)
        except UnsupportedNodeError:
            return link, None
        steps.append(walk.steps)
        upstream = incoming(walk.socket)
        if upstream is None:
            return link, None
        if not walk.colour_input and _output_is_colour(upstream.from_node, upstream.from_socket.identifier):
            steps.append([{"kind": "grey"}])  # a colour into the node's float input
        link = upstream
    return link, None
