"""Helpers shared by the tests that render inside headless Blender (the bpy module)."""

import bpy
import numpy as np

import addon
from tools import blender_scenes, exr

# The world colour of the test scenes (the background and, with AO or GI, the sky).
WORLD = (0.1, 0.2, 0.3)


def plane_under_light(watts=100.0, height=2.0, albedo=0.5, ortho_half=2.0):
    """A 10 x 10 plane at z = 0, a point light above its centre, an orthographic camera
    looking straight down; 32 x 32 pixels, 4 samples."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    material = blender_scenes._principled("Grey", (albedo, albedo, albedo))
    vertices = [(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)]
    blender_scenes._add_mesh_object("Plane", vertices, [(0, 1, 2, 3)], material)
    blender_scenes._add_point_light("Light", (0, 0, height), watts)
    camera = blender_scenes._add_camera((0, 0, 10), (0, 0, 0), (0, 1, 0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 2 * ortho_half
    blender_scenes._set_world(WORLD)
    scene.render.engine = "TANDEM"
    scene.render.resolution_x = scene.render.resolution_y = 32
    scene.render.resolution_percentage = 100
    scene.tandem.samples = 4
    return scene


# The EXR round trip lives with the scene builders, where the benchmarks use it too.
render_to_pixels = blender_scenes.render_to_pixels


def render_to_layers(scene, path):
    """Renders with write_still into a multilayer EXR (every pass of every view layer) and
    reads it back: {'Layer.Pass.Channel': (H, W) float32}, rows bottom-up like Blender's
    pixels."""
    image = scene.render.image_settings
    if "media_type" in image.bl_rna.properties:  # Blender 5.0+
        image.media_type = "MULTI_LAYER_IMAGE"
    else:
        image.file_format = "OPEN_EXR_MULTILAYER"
    image.color_depth = "32"
    scene.render.filepath = str(path)
    scene.render.use_file_extension = False
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        if "media_type" in image.bl_rna.properties:
            image.media_type = "IMAGE"
    return {name: np.flipud(values) for name, values in exr.read_exr(path).items()}


def layer_pass(channels, name, chan_ids, layer="ViewLayer"):
    """One pass of render_to_layers' result as (H, W, len(chan_ids))."""
    return exr.read_pass(channels, layer, name, chan_ids)


def use_cycles(
    scene, samples, max_bounces=0, glossy_bounces=0, transmission_bounces=0, transparent_bounces=0, diffuse_bounces=0
):
    """Cycles on the CPU as a reference: fixed samples, no denoising, no adaptive sampling,
    a one-pixel box filter (Tandem's pixel), direct light only unless bounces are asked.
    Tandem's max depth N is Cycles' N glossy and N transmission bounces (and max bounces
    N); its alpha pass-throughs are Cycles' transparent bounces (Tandem allows 8); its GI
    bounces Cycles' diffuse bounces."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0
    scene.cycles.max_bounces = max_bounces
    scene.cycles.diffuse_bounces = diffuse_bounces
    scene.cycles.glossy_bounces = glossy_bounces
    scene.cycles.transmission_bounces = transmission_bounces
    scene.cycles.transparent_max_bounces = transparent_bounces
    scene.cycles.volume_bounces = 0
    # Exact estimates, as Tandem's: no clamping of bright samples (Cycles clamps indirect
    # light at 10 by default) and no Filter Glossy, which raises the roughness of surfaces
    # seen after a rough bounce.
    scene.cycles.sample_clamp_direct = 0.0
    scene.cycles.sample_clamp_indirect = 0.0
    scene.cycles.blur_glossy = 0.0


def comparison_scene(size, ortho_scale=4.0):
    """An empty scene for Tandem-against-Cycles tests: an orthographic camera at z = 10
    looking down, a black world, size x size pixels."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    camera = blender_scenes._add_camera((0, 0, 10), (0, 0, 0), (0, 1, 0))
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = ortho_scale
    blender_scenes._set_world((0.0, 0.0, 0.0), strength=0.0)
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    return scene


def add_light(kind, location, rotation=(0.0, 0.0, 0.0), glossy=False, **settings):
    """A light of `kind` ('POINT', 'SPOT', 'SUN', 'AREA') with the given settings. Tandem
    renders a light's effect on surfaces, not the light itself, so the camera does not see
    it, and unless `glossy`, nor do glossy rays (in Cycles that also keeps its light off
    glossy surfaces: a light lighting rough metal must be `glossy`)."""
    light = bpy.data.lights.new(kind.title(), type=kind)
    for key, value in settings.items():
        setattr(light, key, value)
    obj = bpy.data.objects.new(kind.title(), light)
    obj.location = location
    obj.rotation_euler = rotation
    obj.visible_camera = False
    obj.visible_glossy = glossy
    bpy.context.scene.collection.objects.link(obj)
    return obj


def render_tandem_and_cycles(scene, where, tandem_samples, cycles_samples, max_depth=1, gi_bounces=0, **cycles_bounces):
    """The scene's RGB as Tandem (direct light, `max_depth` levels, `gi_bounces` diffuse
    bounces) and as Cycles (use_cycles with `cycles_bounces`, and as many diffuse bounces)
    render it, as float64 (H, W, 3) each."""
    scene.render.engine = "TANDEM"
    scene.tandem.samples = tandem_samples
    scene.tandem.max_depth = max_depth
    scene.tandem.ao_samples = 0
    scene.tandem.gi_bounces = gi_bounces
    tandem = render_to_pixels(scene, where)[..., :3].astype(np.float64)
    use_cycles(scene, cycles_samples, diffuse_bounces=gi_bounces, **cycles_bounces)
    cycles = render_to_pixels(scene, where)[..., :3].astype(np.float64)
    return tandem, cycles


def smooth_mask(image, floor):
    """Pixels where `image` changes slowly: no neighbour's luminance differs by more than 10 %."""
    lum = image.sum(axis=-1)
    height, width = lum.shape
    padded = np.pad(lum, 1, mode="edge")
    change = np.zeros_like(lum)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            change = np.maximum(change, np.abs(padded[1 + dy : 1 + dy + height, 1 + dx : 1 + dx + width] - lum))
    return change <= 0.1 * np.maximum(lum, floor)


def compare_images(tandem, cycles, mask=None):
    """The agreement of two (H, W, 3) images over `mask` (default: all): the largest relative
    error of a channel mean, and per-pixel luminance errors (median, 95th percentile) over
    the pixels where Cycles' image changes slowly (a sub-pixel difference at an edge is a
    large relative one), relative to at least 5 % of the mean luminance."""
    if mask is None:
        mask = np.ones(tandem.shape[:2], bool)
    mean_t, mean_c = tandem[mask].mean(axis=0), cycles[mask].mean(axis=0)
    assert (mean_c > 1e-3).all(), f"the Cycles image is black: {mean_c}"
    lum_t, lum_c = tandem.sum(axis=-1), cycles.sum(axis=-1)
    floor = 0.05 * lum_c[mask].mean()
    kept = mask & smooth_mask(cycles, floor)
    relative = np.abs(lum_t - lum_c)[kept] / np.maximum(lum_c[kept], floor)
    return {
        "mean_error": float(np.max(np.abs(mean_t / mean_c - 1.0))),
        "mean_t": mean_t,
        "mean_c": mean_c,
        "median": float(np.median(relative)),
        "p95": float(np.percentile(relative, 95)),
        "kept": float(kept.sum() / mask.sum()),
    }


class Agreements(dict):
    """A test module's Tandem-against-Cycles agreements (compare_images), by case name."""

    def compare(self, name, tandem, cycles, mask=None):
        self[name] = compare_images(tandem, cycles, mask)
        return self[name]

    def print(self):
        """One line per case (seen with pytest -s)."""
        for name, m in self.items():
            print(
                f"\n{name:20s} channel means off by {m['mean_error'] * 100:5.2f} %  per pixel: median "
                f"{m['median'] * 100:5.2f} %  p95 {m['p95'] * 100:5.2f} %  ({m['kept'] * 100:.0f} % of pixels kept)"
            )


def engine_registered_for(agreements):
    """The body of a module fixture: Tandem registered while the module runs, then its
    agreements printed."""
    addon.register()
    yield
    addon.unregister()
    agreements.print()
