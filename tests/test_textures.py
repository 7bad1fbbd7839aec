"""Image textures on the base colour (native renderer): bilinear lookups at Blender's texel
centres, the three extension modes, validation of bad texture input."""

import numpy as np
import pytest
from render_inputs import make_job, render_image

SIZE = 32  # pixels per side; the quad fills the image exactly
# Camera samples are jittered over the pixel (a box filter), so each pixel is the texture's
# mean over its area: the reference averages SUB x SUB points per pixel, and the render
# takes enough samples for that mean to within about 1 %.
SUB = 8
SAMPLES = 64


def quad(uv_scale=1.0, uv_offset=0.0):
    """A 4 x 4 quad at z = 0 seen by the default orthographic camera, with UVs (x + 2) / 4
    (times `uv_scale`, plus `uv_offset`) at its corners, as corner_uvs per triangle."""
    vertices = np.array([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], np.float32)
    indices = np.array([(0, 1, 2), (0, 2, 3)], np.uint32)
    corner_uv = ((vertices[:, :2] + 2.0) / 4.0) * uv_scale + uv_offset
    return vertices, indices, corner_uv[indices.reshape(-1)].astype(np.float32)


def mirrored(i, n):
    """Texel index i of a mirrored tiling of n texels: periodic in 2n, the second copy reversed."""
    m = np.mod(i, 2 * n)
    return np.where(m < n, m, 2 * n - 1 - m)


def closest(texels, u, v, extension):
    """Reference nearest-texel lookup: the texel (floor(u w), floor(v h)) the point lies in."""
    h, w, _ = texels.shape
    tx, ty = np.floor(u * w).astype(int), np.floor(v * h).astype(int)
    if extension == "repeat":
        tx, ty = tx % w, ty % h
    elif extension == "mirror":
        tx, ty = mirrored(tx, w), mirrored(ty, h)
    elif extension == "extend":
        tx, ty = np.clip(tx, 0, w - 1), np.clip(ty, 0, h - 1)
    out = texels[np.clip(ty, 0, h - 1), np.clip(tx, 0, w - 1)]
    if extension == "clip":
        out = np.where(((tx >= 0) & (tx < w) & (ty >= 0) & (ty < h))[..., None], out, 0.0)
    return out


def texel_address(tx, ty, w, h, extension):
    """Texel indices (tx, ty) wrapped, mirrored or clamped into the image by `extension`,
    and where they count (Clip: only inside the image)."""
    if extension == "repeat":
        return tx % w, ty % h, np.ones(np.shape(tx), bool)
    if extension == "mirror":
        return mirrored(tx, w), mirrored(ty, h), np.ones(np.shape(tx), bool)
    keep = np.ones(np.shape(tx), bool) if extension == "extend" else (tx >= 0) & (tx < w) & (ty >= 0) & (ty < h)
    return np.clip(tx, 0, w - 1), np.clip(ty, 0, h - 1), keep


def bilinear(texels, u, v, extension):
    """Reference lookup in float64 with the conventions of native/src/render/texture.h."""
    h, w, _ = texels.shape
    if extension == "repeat":
        u, v = u - np.floor(u), v - np.floor(v)
    x, y = u * w - 0.5, v * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    out = np.zeros((*u.shape, 3))
    for dy in (0, 1):
        for dx in (0, 1):
            tx, ty, keep = texel_address(x0 + dx, y0 + dy, w, h, extension)
            weight = (fx if dx else 1 - fx) * (fy if dy else 1 - fy)
            out += np.where(keep[..., None], texels[ty, tx] * weight, 0.0)
    if extension == "clip":
        outside = (u < 0) | (u > 1) | (v < 0) | (v > 1)
        out[outside] = 0.0
    return out


def cubic(texels, u, v, extension):
    """Reference uniform cubic B-spline lookup over the 4 x 4 nearest texel centres."""
    h, w, _ = texels.shape
    if extension == "repeat":
        u, v = u - np.floor(u), v - np.floor(v)
    x, y = u * w - 0.5, v * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    tx, ty = (x - x0)[..., None], (y - y0)[..., None]

    def weights(t):
        return [(1 - t) ** 3 / 6, (3 * t**3 - 6 * t**2 + 4) / 6, (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6, t**3 / 6]

    wx, wy = weights(tx), weights(ty)
    out = np.zeros((*u.shape, 3))
    for j in range(4):
        for i in range(4):
            cx, cy, keep = texel_address(x0 + i - 1, y0 + j - 1, w, h, extension)
            out += np.where(keep[..., None], texels[cy, cx] * wx[i] * wy[j], 0.0)
    return out  # Clip: black taps past the image, no cut at its edge (Cycles' cubic lookup)


def render(vertices, indices, samples=SAMPLES, **kwargs):
    job = make_job(
        vertices,
        indices,
        width=SIZE,
        height=SIZE,
        albedo=(1.0, 1.0, 1.0),
        world_color=(0, 0, 0),
        samples=samples,
        **kwargs,
    )
    image, _ = render_image(job, SIZE, SIZE)
    return image[..., :3].astype(np.float64)


def srgb_decode(values):
    return np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4)


@pytest.mark.parametrize(
    ("extension", "uv_scale", "uv_offset", "colorspace", "interpolation"),
    [
        ("repeat", 1.0, 0.0, "linear", "linear"),
        ("repeat", 2.5, -0.3, "linear", "linear"),
        ("extend", 1.6, -0.3, "linear", "linear"),
        ("clip", 1.6, -0.3, "linear", "linear"),
        ("mirror", 2.5, -0.3, "linear", "linear"),
        ("repeat", 1.0, 0.0, "srgb", "linear"),
        ("repeat", 2.5, -0.3, "linear", "closest"),
        ("mirror", 2.5, -0.3, "linear", "closest"),
        ("clip", 1.6, -0.3, "srgb", "closest"),
        ("repeat", 2.5, -0.3, "linear", "cubic"),
        ("extend", 1.6, -0.3, "srgb", "cubic"),
        ("clip", 1.6, -0.3, "linear", "cubic"),
    ],
)
def test_texture_lookup_matches_bilinear_reference(extension, uv_scale, uv_offset, colorspace, interpolation, rng):
    texels = rng.uniform(0.05, 1.0, (5, 7, 3)).astype(np.float32)
    vertices, indices, uvs = quad(uv_scale, uv_offset)
    white = render(vertices, indices)
    textured = render(
        vertices,
        indices,
        textures=[{"pixels": texels, "extension": extension, "colorspace": colorspace, "interpolation": interpolation}],
        base_color_texture=np.array([0], np.int32),
        corner_uvs=uvs,
    )
    # Same seed, same samples: the ratio is the texture's mean over each pixel (the light
    # hardly changes across one pixel).
    points = (np.arange(SIZE * SUB) + 0.5) / (SIZE * SUB)
    u, v = np.meshgrid(points * uv_scale + uv_offset, points * uv_scale + uv_offset)
    lookup = {"closest": closest, "cubic": cubic}.get(interpolation, bilinear)
    fine = lookup(texels.astype(np.float64), u, v, extension)
    if colorspace == "srgb":  # decoded after interpolation, as Cycles does
        fine = srgb_decode(fine)
    blocks = fine.reshape(SIZE, SUB, SIZE, SUB, 3)
    expected = blocks.mean(axis=(1, 3))
    assert (white > 1e-4).all()
    ratio = textured / white
    if interpolation == "closest":
        # A pixel across a texel's edge averages a step, which 64 jittered samples resolve
        # only to their noise: those are left out here (the mean below keeps them).
        edges = np.arange(SIZE + 1) / SIZE * uv_scale + uv_offset  # pixel edges in UV (the view is the quad)
        h, w, _ = texels.shape
        within_u, within_v = (np.diff(np.floor(edges * n)) == 0 for n in (w, h))
        inside = within_v[:, None] & within_u[None, :]
        assert inside.mean() > 0.25
        np.testing.assert_allclose(ratio[inside], expected[inside], atol=0.02)
    else:
        np.testing.assert_allclose(ratio, expected, atol=0.02)  # measured: at most 0.006
    # A texel-centre convention off by half a texel would move every edge by about 2 pixels
    # (nearest texels: the steps' noise, measured 0.009).
    assert np.abs(ratio - expected).mean() < (0.015 if interpolation == "closest" else 0.003)  # measured: 0.0009


def affine_of(uv_map):
    """The 3 x 4 texture transform of a 2 x 3 map of (u, v, 1) (z passed through)."""
    m = np.asarray(uv_map, np.float64)
    return np.array([[m[0, 0], m[0, 1], 0, m[0, 2]], [m[1, 0], m[1, 1], 0, m[1, 2]], [0, 0, 1, 0]])


def test_a_transform_reads_the_image_where_transformed_uvs_would(rng):
    """A texture's transform (the Mapping and Vector Math nodes before the image) reads
    each point where corner UVs carrying the same affine map would: UVs interpolate
    linearly across a triangle, so mapping before or after agrees to float rounding."""
    texels = rng.uniform(0.05, 1.0, (5, 7, 3)).astype(np.float32)
    vertices, indices, uvs = quad()
    angle = 0.6
    transform = np.array(
        [[2.5 * np.cos(angle), -1.5 * np.sin(angle), 0.3], [2.5 * np.sin(angle), 1.5 * np.cos(angle), -0.2]]
    )
    for extension in ("repeat", "mirror", "extend", "clip"):
        mapped = render(
            vertices,
            indices,
            textures=[{"pixels": texels, "extension": extension, "transform": affine_of(transform)}],
            base_color_texture=np.array([0], np.int32),
            corner_uvs=uvs,
        )
        moved = (uvs.astype(np.float64) @ transform[:, :2].T + transform[:, 2]).astype(np.float32)
        premapped = render(
            vertices,
            indices,
            textures=[{"pixels": texels, "extension": extension}],
            base_color_texture=np.array([0], np.int32),
            corner_uvs=moved,
        )
        np.testing.assert_allclose(mapped, premapped, rtol=1e-4, atol=1e-6, err_msg=extension)


def test_a_texture_of_corner_coordinates_reads_their_transformed_point(rng):
    """Source "coordinates": the texture reads corner_coords (Blender's Generated or Object)
    through its 3 x 4 transform; coordinates (2u, 5, v) taken to (u, v) read the image as
    the UVs do."""
    texels = rng.uniform(0.05, 1.0, (5, 7, 3)).astype(np.float32)
    vertices, indices, uvs = quad()
    coords = np.stack([2.0 * uvs[:, 0], np.full(len(uvs), 5.0), uvs[:, 1]], axis=1).astype(np.float32)
    transform = np.array([[0.5, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]])
    base = {"base_color_texture": np.array([0], np.int32)}
    from_coords = render(
        vertices,
        indices,
        textures=[{"pixels": texels, "source": "coordinates", "transform": transform}],
        corner_coords=coords,
        **base,
    )
    from_uvs = render(vertices, indices, textures=[{"pixels": texels}], corner_uvs=uvs, **base)
    np.testing.assert_allclose(from_coords, from_uvs, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
@pytest.mark.parametrize("extension", ["repeat", "mirror", "extend", "clip"])
def test_uv_transforms_far_past_the_image_read_texels_of_it(extension, interpolation):
    """Mapped coordinates of 1e30 and beyond float (Extend clamps them before the texel
    index, so no integer overflows): every value is one of the image's (or Clip's black),
    also through the cubic B-spline (whose weights keep it within the texels)."""
    pixels = np.array([[(0.2, 0.2, 0.2), (0.6, 0.6, 0.6)]], np.float32)
    vertices, indices, uvs = quad()
    for scale in (1e30, 1e300):
        transform = affine_of([[scale, 0, 0], [0, scale, 0]])
        image = render(
            vertices,
            indices,
            samples=4,
            textures=[
                {"pixels": pixels, "extension": extension, "interpolation": interpolation, "transform": transform}
            ],
            base_color_texture=np.array([0], np.int32),
            corner_uvs=uvs,
        )
        white = render(vertices, indices, samples=4)
        assert np.isfinite(image).all()
        assert (image <= 0.6 * white * (1 + 1e-5) + 1e-7).all()
        if extension != "clip":  # texels of the image, not black (Clip is black out there)
            assert (image >= 0.2 * white * (1 - 1e-5) - 1e-7).all()


def test_texture_multiplies_the_base_color_and_rgba_pixels_are_accepted():
    vertices, indices, uvs = quad()
    pixels = np.ones((2, 2, 4), np.float32)
    pixels[..., :3] = (0.5, 0.25, 1.0)
    pixels[..., 3] = 0.0  # alpha is not used
    plain = render(vertices, indices)
    textured = render(
        vertices,
        indices,
        base_colors=[(0.5, 1.0, 1.0)],
        textures=[{"pixels": pixels}],
        base_color_texture=np.array([0], np.int32),
        corner_uvs=uvs,
    )
    np.testing.assert_allclose(textured / plain, np.broadcast_to((0.25, 0.25, 1.0), plain.shape), rtol=1e-5)


def test_materials_without_a_texture_need_no_uvs():
    vertices, indices, _ = quad()
    pixels = np.full((2, 2, 3), 0.5, np.float32)
    # A texture nobody uses and no corner_uvs: the image is the untextured one.
    np.testing.assert_array_equal(
        render(vertices, indices, textures=[{"pixels": pixels}], base_color_texture=np.array([-1], np.int32)),
        render(vertices, indices),
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"textures": [{"pixels": np.ones((2, 2), np.float32)}]}, r"shape \(H, W, 3\)"),
        ({"textures": [{"pixels": np.full((2, 2, 3), np.nan, np.float32)}]}, "non-finite texel"),
        ({"textures": [{"pixels": np.ones((2, 2, 3), np.float32), "extension": "spiral"}]}, r"\['extension'\] must be"),
        (
            {"textures": [{"pixels": np.ones((2, 2, 3), np.float32), "interpolation": "smart"}]},
            r"\['interpolation'\] must be 'linear', 'closest' or 'cubic'",
        ),
        ({"textures": [np.ones((2, 2, 3), np.float32)]}, "must be a dict"),
        (
            {"textures": [{"pixels": np.ones((2, 2, 3), np.float32), "transform": np.eye(3)}]},
            r"\['transform'\] must be a 3 x 4 affine map",
        ),
        (
            {
                "textures": [
                    {"pixels": np.ones((2, 2, 3), np.float32), "transform": affine_of([[np.inf, 0, 0], [0, 1, 0]])}
                ]
            },
            r"\['transform'\] must be finite",
        ),
        (
            {"textures": [{"pixels": np.ones((2, 2, 3), np.float32), "source": "generated"}]},
            r"\['source'\] must be 'uv' or 'coordinates'",
        ),
        ({"textures": [{"pixels": np.ones((2, 2, 3), np.float32), "colorspace": "aces"}]}, "'linear' or 'srgb'"),
        ({"base_color_texture": np.array([0], np.int32)}, "index into textures"),
        ({"corner_uvs": np.zeros((5, 2), np.float32)}, "3 rows per triangle"),
        ({"corner_uvs": np.full((6, 2), np.inf, np.float32)}, "not finite"),
        ({"corner_coords": np.zeros((5, 3), np.float32)}, "corner_coords must have 3 rows per triangle"),
        ({"corner_coords": np.full((6, 3), np.nan, np.float32)}, "corner_coords row 0 is not finite"),
    ],
)
def test_bad_texture_input_raises_value_error(kwargs, message):
    vertices, indices, _ = quad()
    with pytest.raises(ValueError, match=message):
        make_job(vertices, indices, **kwargs)
