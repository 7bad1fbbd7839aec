"""Helpers shared by the tests that render inside headless Blender (the bpy module)."""

import bpy
import numpy as np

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


def use_cycles(scene, samples, max_bounces=0, glossy_bounces=0):
    """Cycles on the CPU as a reference: fixed samples, no denoising, no adaptive sampling,
    a one-pixel box filter (Tandem's pixel), direct light only unless bounces are asked."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0
    scene.cycles.max_bounces = max_bounces
    scene.cycles.diffuse_bounces = 0
    scene.cycles.glossy_bounces = glossy_bounces
    scene.cycles.transmission_bounces = 0
    scene.cycles.transparent_max_bounces = 0
    scene.cycles.volume_bounces = 0
