"""Helpers shared by the tests that render inside headless Blender (the bpy module)."""

import bpy
import numpy as np


def render_to_pixels(scene, tmp_path):
    """Renders with write_still into a linear EXR and reads it back as (H, W, 4)."""
    path = tmp_path / "render.exr"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(path)
    scene.render.use_file_extension = False
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    try:
        width, height = image.size
        pixels = np.empty(width * height * 4, np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return pixels.reshape(height, width, 4)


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
