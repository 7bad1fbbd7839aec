"""Image textures: the pixels of Image Texture nodes as RGB float arrays, one entry per
image, extension mode and output (the node's Color, or its Alpha as a grey image), in the
form RenderJob's `textures` takes. 8-bit sRGB images are handed over encoded and decoded
after interpolation, as Cycles does; alpha is never encoded. The Color of an 8-bit image
with alpha is associated with it (premultiplied) as Cycles makes it, unless the node's
Alpha output is used, which Cycles takes as the sign to give the colour unassociated."""

import numpy as np

# Image colour spaces whose byte values are sRGB-encoded (decoded after interpolation by
# the renderer); float images are scene-linear in Blender's buffers already.
SRGB_SPACES = frozenset({"sRGB"})
# Colour spaces whose values are used as they are.
LINEAR_SPACES = frozenset({"Non-Color", "Linear Rec.709", "Linear", "Linear CIE-XYZ E", "Raw"})
# Data colour spaces: Cycles associates no alpha with their colour.
DATA_SPACES = frozenset({"Non-Color"})
EXTENSIONS = {"REPEAT": "repeat", "EXTEND": "extend", "CLIP": "clip", "MIRROR": "mirror"}
# The Image Texture node's interpolations Tandem samples as Blender names them; Cubic and
# Smart are rendered as Linear (with a warning).
INTERPOLATIONS = {"Linear": "linear", "Closest": "closest"}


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


def _uv_map_of(node, owner, warnings):
    """The UV map an Image Texture node reads: its Vector input's UV Map node, or the
    active render map ("") when unlinked or fed by Texture Coordinate's UV."""
    vector = node.inputs.get("Vector")
    if vector is None or not vector.is_linked:
        return ""
    link = vector.links[0]
    source = link.from_node
    if source.type == "UVMAP":
        return source.uv_map
    if source.type == "TEX_COORD" and link.from_socket.name == "UV":
        return ""
    warnings.append(f"{owner}: texture coordinates from a '{source.name}' node are not supported, using the UV map")
    return ""


class TextureTable:
    """Textures in the order RenderJob indexes them; an image is read once per extension,
    interpolation and output."""

    def __init__(self):
        self.entries = []
        self._index = {}

    def image_texture(self, material, input_name, link, warnings):
        """(texture index, UV map) of the Image Texture feeding the link into `input_name`
        (its Color, or its Alpha output), or None (with a warning) when the link is
        something else or the image is unusable."""
        owner = f"material '{material.name}'"
        node = link.from_node
        if node.type != "TEX_IMAGE" or node.image is None:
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
        key = (node.image.as_pointer(), extension, interpolation, output, alpha_used)
        if key not in self._index:
            read = image_pixels(node.image, warnings, owner, output, alpha_used)
            if read is None:
                return None
            pixels, encoding = read
            self._index[key] = len(self.entries)
            self.entries.append(
                {"pixels": pixels, "extension": extension, "interpolation": interpolation, "colorspace": encoding}
            )
        return self._index[key], _uv_map_of(node, owner, warnings)
