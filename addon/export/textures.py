"""Image textures: the pixels of Image Texture nodes as RGB float arrays, one entry per
image, extension mode and output (the node's Color, or its Alpha as a grey image), in the
form RenderJob's `textures` takes. 8-bit sRGB images are handed over encoded and decoded
after interpolation, as Cycles does; alpha is never encoded. The Color of an 8-bit image
with alpha is associated with it (premultiplied) as Cycles makes it, unless the node's
Alpha output is used, which Cycles takes as the sign to give the colour unassociated."""

from dataclasses import dataclass

import numpy as np

from .colour_nodes import image_chain, incoming

# Image colour spaces whose byte values are sRGB-encoded (decoded after interpolation by
# the renderer); float images are scene-linear in Blender's buffers already.
SRGB_SPACES = frozenset({"sRGB"})
# Colour spaces whose values are used as they are.
LINEAR_SPACES = frozenset({"Non-Color", "Linear Rec.709", "Linear", "Linear CIE-XYZ E", "Raw"})
# Data colour spaces: Cycles associates no alpha with their colour.
DATA_SPACES = frozenset({"Non-Color"})
EXTENSIONS = {"REPEAT": "repeat", "EXTEND": "extend", "CLIP": "clip", "MIRROR": "mirror"}
# The Image Texture node's interpolations as RenderJob names them (Smart is Cubic in
# Cycles' CPU kernels, which Tandem's renders are compared with).
INTERPOLATIONS = {"Linear": "linear", "Closest": "closest", "Cubic": "cubic", "Smart": "cubic"}


def _image_alpha(image, pixels):
    """The (H, W, 1) alpha of an image's pixels, or None where the image has none to Cycles
    (no alpha channel, or Alpha mode None)."""
    if pixels.shape[2] not in (2, 4) or getattr(image, "alpha_mode", "STRAIGHT") == "NONE":
        return None
    return pixels[..., -1:]


def _colour_as_cycles_gives_it(image, rgb, alpha, alpha_used):
    """The Color output of an 8-bit image with `alpha`, as Cycles computes it: it loads such
    images associated (premultiplied in their encoding, from Blender's straight buffer) and
    divides the colour by alpha again only where the node's Alpha output is used. Data
    images and channel-packed alpha are left alone. Float images are read as their buffer
    holds them: how Cycles associates theirs differs between Blender 5.0 and 5.1 (measured
    on a generated image at alpha 0.5: the buffer taken as premultiplied in 5.0, as straight
    in 5.1), so no one rule matches both."""
    if alpha is None or image.is_float or image.colorspace_settings.name in DATA_SPACES:
        return rgb
    if getattr(image, "alpha_mode", "STRAIGHT") == "CHANNEL_PACKED":
        return rgb
    return rgb if alpha_used else rgb * alpha


def image_pixels(image, warnings, owner, output="Color", alpha_used=False):
    """((H, W, 3) float32 pixels of a Blender image, rows bottom-up, "linear" or "srgb"),
    or None (with a warning) when the image has no pixels. `output` "Alpha": its alpha
    channel in all three (1 where the image has none), linear; "Color": its colour, as
    Cycles associates it with alpha, `alpha_used` saying whether the node's Alpha output is."""
    width, height = image.size
    channels = image.channels
    if width == 0 or height == 0 or channels == 0:
        warnings.append(f"{owner}: image '{image.name}' has no pixels (missing file?), using the unlinked value")
        return None
    flat = np.empty(width * height * channels, np.float32)
    image.pixels.foreach_get(flat)
    pixels = flat.reshape(height, width, channels)
    # Blender's buffers hold alpha in the last channel of RGBA and grey + alpha.
    alpha = _image_alpha(image, pixels)
    if output == "Alpha":
        if alpha is None:
            alpha = np.ones((height, width, 1), np.float32)
        return np.ascontiguousarray(np.repeat(alpha, 3, axis=2), dtype=np.float32), "linear"
    # Greyscale (and grey + alpha) images: the first channel in all three.
    rgb = pixels[..., :3] if channels >= 3 else np.repeat(pixels[..., :1], 3, axis=2)
    rgb = _colour_as_cycles_gives_it(image, rgb, alpha, alpha_used)
    space = image.colorspace_settings.name
    if space not in SRGB_SPACES | LINEAR_SPACES:
        warnings.append(
            f"{owner}: image '{image.name}' is in colour space '{space}', read as "
            f"{'linear' if image.is_float else 'sRGB'}"
        )
    encoding = "srgb" if not image.is_float and space not in LINEAR_SPACES else "linear"
    return np.ascontiguousarray(rgb, dtype=np.float32), encoding


# Longest chain of coordinate nodes followed from an Image Texture back to its UV map
# (node trees have no cycles; this only bounds the walk).
MAX_COORDINATE_NODES = 64
# Vector Math operations that are affine in the vector they are given, the other operand
# unlinked.
AFFINE_VECTOR_MATH = frozenset({"ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "SCALE"})


def _euler_xyz(rotation):
    """The rotation matrix of Euler angles in XYZ order (Rz Ry Rx), as Cycles'
    euler_to_transform makes it for the Mapping node."""
    cx, cy, cz = np.cos(rotation)
    sx, sy, sz = np.sin(rotation)
    return np.array(
        [
            [cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz],
            [cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz],
            [-sy, cy * sx, cy * cx],
        ]
    )


def _safe_reciprocal(values):
    """1 / v per component, 0 where v is 0: Cycles' safe_divide by a vector."""
    values = np.asarray(values, np.float64)
    return np.divide(1.0, values, out=np.zeros(3), where=values != 0.0)


def _affine(linear, offset=(0.0, 0.0, 0.0)):
    m = np.eye(4)
    m[:3, :3] = linear
    m[:3, 3] = offset
    return m


def _unlinked_value(node, name, owner, warnings):
    socket = node.inputs[name]
    if incoming(socket) is not None:
        warnings.append(f"{owner}: the {name} of '{node.name}' is linked; using its unlinked value")
    return np.array(socket.default_value[:], np.float64) if socket.type == "VECTOR" else float(socket.default_value)


def _mapping_affine(node, owner, warnings):
    """The Mapping node as a 4 x 4 affine map of its Vector (Cycles' svm_mapping), or None
    (with a warning) for the Normal type, which normalizes."""
    kind = node.vector_type
    if kind == "NORMAL":
        warnings.append(f"{owner}: a Normal Mapping node on texture coordinates is not supported; using the UV map")
        return None
    rotation = _euler_xyz(_unlinked_value(node, "Rotation", owner, warnings))
    scale = _unlinked_value(node, "Scale", owner, warnings)
    if kind == "TEXTURE":
        # The inverse of Point: v' = (R^T (v - L)) / S.
        location = _unlinked_value(node, "Location", owner, warnings)
        linear = _safe_reciprocal(scale)[:, None] * rotation.T
        return _affine(linear, -linear @ location)
    location = _unlinked_value(node, "Location", owner, warnings) if kind == "POINT" else np.zeros(3)
    return _affine(rotation * scale[None, :], location)


def _vector_math_affine(node, socket, owner, warnings):
    """A Vector Math node as an affine map of its input `socket` (the other one unlinked),
    or None (with a warning) when the operation is not affine in it."""
    operation = node.operation
    through_first = socket == node.inputs[0]
    if operation not in AFFINE_VECTOR_MATH or (not through_first and operation in ("SCALE", "DIVIDE")):
        role = "the divisor of " if operation == "DIVIDE" else ""
        warnings.append(
            f"{owner}: texture coordinates as {role}a Vector Math '{operation.title()}' are not supported, "
            "using the UV map"
        )
        return None
    if operation == "SCALE":
        return _affine(np.eye(3) * _unlinked_value(node, "Scale", owner, warnings))
    constant = np.array(node.inputs[1 if through_first else 0].default_value[:], np.float64)
    if operation == "ADD":
        return _affine(np.eye(3), constant)
    if operation == "SUBTRACT":
        return _affine(np.eye(3), -constant) if through_first else _affine(-np.eye(3), constant)
    if operation == "MULTIPLY":
        return _affine(np.diag(constant))
    return _affine(np.diag(_safe_reciprocal(constant)))  # DIVIDE: Cycles' safe_divide, 0 where the divisor is


# Texture Coordinate outputs Tandem reads, by the source they give: the UV map, or the
# corner coordinates of this kind (mesh.py makes them per triangle).
COORDINATE_OUTPUTS = {"UV": None, "Generated": "generated", "Object": "object"}


@dataclass(frozen=True)
class TextureReads:
    """Where a texture is read: a UV map ("" = the active render map), or corner
    coordinates of a kind ("generated" or "object"); exactly one is set."""

    uv_map: str | None = ""
    coordinates: str | None = None


def _texture_coordinates(node, owner, warnings, default=None):
    """(TextureReads, 3 x 4 transform or None) of a texture node's Vector input: the UV map
    of a UV Map node, the active render map when fed by Texture Coordinate's UV, `default`
    when unlinked (the active render map if None), or Texture Coordinate's Generated or
    Object coordinates; through any chain of Mapping
    and Vector Math nodes, as the affine map of the source point they make (the UV as
    (u, v, 0))."""
    transform = np.eye(4)  # the texture's point from the vector the walk has reached
    default = default or TextureReads()  # an unlinked Vector: an image's UVs, a pattern's Generated
    socket = node.inputs.get("Vector")
    if socket is None:
        return default, None
    reads = default
    for _ in range(MAX_COORDINATE_NODES):
        link = incoming(socket)
        if link is None:
            if socket != node.inputs["Vector"]:
                # An unlinked vector input along the chain: its value, at every point.
                constant = transform @ np.append(np.array(socket.default_value[:], np.float64), 1.0)
                transform = _affine(np.zeros((3, 3)), constant[:3])
            break
        source = link.from_node
        if source.type == "UVMAP":
            reads = TextureReads(uv_map=source.uv_map)
            break
        if source.type == "TEX_COORD" and link.from_socket.name in COORDINATE_OUTPUTS:
            kind = COORDINATE_OUTPUTS[link.from_socket.name]
            reads = TextureReads() if kind is None else TextureReads(uv_map=None, coordinates=kind)
            if kind == "object" and source.object is not None:
                warnings.append(
                    f"{owner}: Object coordinates of another object ('{source.object.name}') are not supported; "
                    "using each object's own"
                )
            break
        if source.type not in ("MAPPING", "VECT_MATH"):
            what = (
                f"Texture Coordinate's {link.from_socket.name}"
                if source.type == "TEX_COORD"
                else f"a '{source.name}' node"
            )
            warnings.append(f"{owner}: texture coordinates from {what} are not supported, using the UV map")
            return TextureReads(), None
        if source.mute:  # a muted node passes its first input through
            socket = source.inputs[0]
            continue
        if source.type == "MAPPING":
            affine, socket = _mapping_affine(source, owner, warnings), source.inputs["Vector"]
        else:
            linked = [s for s in source.inputs[:2] if s.enabled and incoming(s) is not None]
            if len(linked) == 2:
                warnings.append(
                    f"{owner}: texture coordinates through a Vector Math node with both vectors linked are not "
                    "supported, using the UV map"
                )
                return TextureReads(), None
            socket = linked[0] if linked else source.inputs[0]
            affine = _vector_math_affine(source, socket, owner, warnings)
        if affine is None:
            return TextureReads(), None
        transform = transform @ affine
    else:
        warnings.append(
            f"{owner}: texture coordinates through more than {MAX_COORDINATE_NODES} nodes, using the UV map"
        )
        return TextureReads(), None
    if np.array_equal(transform, np.eye(4)):
        return reads, None
    return reads, transform[:3]


# Procedural texture nodes: their kind in RenderJob's textures and the inputs read, each
# (node input, entry key); other inputs linked are reported.
PROCEDURAL_NODES = {
    "TEX_CHECKER": ("checker", (("Color1", "color1"), ("Color2", "color2"), ("Scale", "scale"))),
    "TEX_GRADIENT": ("gradient", ()),
    "TEX_BRICK": (
        "brick",
        (
            ("Color1", "color1"),
            ("Color2", "color2"),
            ("Mortar", "mortar"),
            ("Scale", "scale"),
            ("Mortar Size", "mortar_size"),
            ("Mortar Smooth", "mortar_smooth"),
            ("Bias", "bias"),
            ("Brick Width", "brick_width"),
            ("Row Height", "row_height"),
        ),
    ),
    "TEX_WAVE": (
        "wave",
        (
            ("Scale", "scale"),
            ("Distortion", "distortion"),
            ("Detail", "detail"),
            ("Detail Scale", "detail_scale"),
            ("Detail Roughness", "detail_roughness"),
            ("Phase Offset", "phase"),
        ),
    ),
    "TEX_VORONOI": (
        "voronoi",
        (
            ("Scale", "scale"),
            ("Detail", "detail"),
            ("Roughness", "roughness"),
            ("Lacunarity", "lacunarity"),
            ("Exponent", "exponent"),
            ("Randomness", "randomness"),
        ),
    ),
    "TEX_NOISE": (
        "noise",
        (
            ("Scale", "scale"),
            ("Detail", "detail"),
            ("Roughness", "roughness"),
            ("Lacunarity", "lacunarity"),
            ("Distortion", "distortion"),
        ),
    ),
}
# Where an unlinked Vector reads a procedural texture: Generated coordinates, as in Cycles.
GENERATED = TextureReads(uv_map=None, coordinates="generated")


def _ops_key(ops):
    """A hashable form of texture ops (equal for equal steps)."""
    return tuple(
        tuple(
            (name, np.asarray(value).tobytes() if not isinstance(value, (str, bool)) else value)
            for name, value in sorted(step.items())
        )
        for step in ops
    )


class TextureTable:
    """Textures in the order RenderJob indexes them; an image is read once per extension,
    interpolation, output, coordinate map and chain of colour nodes."""

    def __init__(self):
        self.entries = []
        self._index = {}

    def image_texture(self, material, input_name, link, warnings):
        """(texture index, TextureReads) of the Image Texture feeding the link into `input_name`
        (its Color, or its Alpha output, through the colour and math nodes colour_nodes
        reads), or None (with a warning) when the link is something else or the image
        is unusable."""
        owner = f"material '{material.name}'"
        link, ops = image_chain(link)
        node = link.from_node
        if ops is not None and node.type in PROCEDURAL_NODES:
            return self._procedural(node, link.from_socket.identifier, ops, owner, input_name, warnings)
        if ops is None or node.image is None:
            what = "an empty Image Texture" if node.type == "TEX_IMAGE" else f"a '{node.name}' node"
            warnings.append(
                f"{owner}: {input_name} comes from {what}, which is not supported; using the unlinked value"
            )
            return None
        output = link.from_socket.name
        if output not in ("Color", "Alpha"):
            warnings.append(f"{owner}: {input_name} reads the texture's {output}, using its Color")
            output = "Color"
        interpolation = INTERPOLATIONS.get(node.interpolation)
        if interpolation is None:
            warnings.append(f"{owner}: texture interpolation '{node.interpolation}' is rendered as 'Linear'")
            interpolation = "linear"
        if node.projection != "FLAT":
            warnings.append(f"{owner}: texture projection '{node.projection}' is rendered as 'Flat'")
        extension = EXTENSIONS.get(node.extension)
        if extension is None:
            warnings.append(f"{owner}: texture extension '{node.extension}' is rendered as 'Repeat'")
            extension = "repeat"
        alpha_used = output == "Color" and node.outputs["Alpha"].is_linked
        reads, transform = _texture_coordinates(node, owner, warnings)
        mapped = None if transform is None else tuple(transform.reshape(-1).tolist())
        source = "uv" if reads.coordinates is None else "coordinates"
        key = (node.image.as_pointer(), extension, interpolation, output, alpha_used, source, mapped, _ops_key(ops))
        if key not in self._index:
            read = image_pixels(node.image, warnings, owner, output, alpha_used)
            if read is None:
                return None
            pixels, encoding = read
            self._index[key] = len(self.entries)
            entry = {"pixels": pixels, "extension": extension, "interpolation": interpolation, "colorspace": encoding}
            entry["source"] = source
            if transform is not None:
                entry["transform"] = transform
            if ops:
                entry["ops"] = ops
            self.entries.append(entry)
        return self._index[key], reads

    def _procedural(self, node, output, ops, owner, input_name, warnings):
        """(texture index, TextureReads) of a Checker or Noise Texture, or None (with a
        warning) for settings Tandem does not render."""
        kind, inputs = PROCEDURAL_NODES[node.type]
        if kind == "voronoi" and (
            node.voronoi_dimensions != "3D" or node.feature not in ("F1", "F2") or output not in ("Distance", "Color")
        ):
            what = f"the {output} of a {node.voronoi_dimensions} {node.feature.replace('_', ' ')} Voronoi Texture"
            warnings.append(
                f"{owner}: {input_name} comes from {what}; only the Distance and Color of 3D F1 and F2 Voronoi are "
                "supported, using the unlinked value"
            )
            return None
        if kind == "noise" and node.noise_dimensions not in ("2D", "3D"):
            warnings.append(
                f"{owner}: {input_name} comes from a {node.noise_dimensions} Noise Texture; only 2D and 3D noise "
                "are supported, using the unlinked value"
            )
            return None
        entry = {"kind": kind, "output": "fac" if output in ("Fac", "Distance") else "color"}
        for name, key in inputs:
            # By identifier: Blender hides sockets a setting leaves unused (a Voronoi's
            # Exponent but for Minkowski), and a name lookup misses those.
            socket = next(s for s in node.inputs if s.identifier == name)
            if incoming(socket) is not None:
                warnings.append(f"{owner}: the {name} of '{node.name}' is linked; using its unlinked value")
            value = socket.default_value
            entry[key] = tuple(float(v) for v in value[:3]) if hasattr(value, "__len__") else float(value)
        if kind in ("noise", "voronoi"):
            entry["normalize"] = bool(node.normalize)
        if kind == "noise":
            entry["noise"] = node.noise_type.lower()
            entry["dimensions"] = 2 if node.noise_dimensions == "2D" else 3
            for name, key in (("Offset", "offset"), ("Gain", "gain")):
                socket = next(s for s in node.inputs if s.identifier == name)
                if socket.enabled:
                    if incoming(socket) is not None:
                        warnings.append(f"{owner}: the {name} of '{node.name}' is linked; using its unlinked value")
                    entry[key] = float(socket.default_value)
        if kind == "voronoi":
            entry["feature"] = node.feature.lower()
            entry["metric"] = node.distance.lower()
        if kind == "gradient":
            entry["gradient"] = node.gradient_type.lower()
        if kind == "brick":
            entry.update(
                offset=float(node.offset),
                offset_frequency=int(node.offset_frequency),
                squash=float(node.squash),
                squash_frequency=int(node.squash_frequency),
            )
        if kind == "wave":
            entry["wave"] = node.wave_type.lower()
            entry["direction"] = (node.bands_direction if node.wave_type == "BANDS" else node.rings_direction).lower()
            entry["profile"] = node.wave_profile.lower()
        reads, transform = _texture_coordinates(node, owner, warnings, GENERATED)
        entry["source"] = "uv" if reads.coordinates is None else "coordinates"
        if transform is not None:
            entry["transform"] = transform
        if ops:
            entry["ops"] = ops
        key = (
            "procedural",
            repr(sorted((k, v) for k, v in entry.items() if k not in ("transform", "ops"))),
            None if transform is None else tuple(transform.reshape(-1).tolist()),
            _ops_key(ops),
        )
        if key not in self._index:
            self._index[key] = len(self.entries)
            self.entries.append(entry)
        return self._index[key], reads
