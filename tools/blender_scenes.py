"""Scenes for `build.py render`, built inside headless Blender (bpy): the procedural demo
room, the shared OBJ scenes with their benchmark view, or a user's .blend / .obj."""

import math
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

from .scenes import SCENES, scene_path


def _principled(
    name,
    color,
    metallic=0.0,
    transmission=0.0,
    ior=1.45,
    roughness=0.0,
    alpha=1.0,
    distribution="GGX",
    specular_ior_level=0.0,
    specular_tint=(1.0, 1.0, 1.0),
):
    """A Principled BSDF: no specular layer unless `specular_ior_level` is above 0 (Blender's
    default is 0.5); metal, glass and specular layer of the given roughness (smooth by
    default) and GGX distribution (single-scatter "GGX" unless told "MULTI_GGX")."""
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5 creates materials without nodes
        material.use_nodes = True
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Specular IOR Level"].default_value = specular_ior_level
    bsdf.inputs["Specular Tint"].default_value = (*specular_tint, 1.0)
    bsdf.inputs["Metallic"].default_value = metallic
    bsdf.inputs["Transmission Weight"].default_value = transmission
    bsdf.inputs["IOR"].default_value = ior
    bsdf.inputs["Alpha"].default_value = alpha
    if metallic > 0.0 or transmission > 0.0 or specular_ior_level > 0.0:
        bsdf.inputs["Roughness"].default_value = roughness
        bsdf.distribution = distribution
    material.diffuse_color = (*color, 1.0)
    return material


def _emission_material(name, color, strength):
    """A material whose surface is an Emission shader of `color` (RGB) and `strength`."""
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5 creates materials without nodes
        material.use_nodes = True
    tree = material.node_tree
    for node in [n for n in tree.nodes if n.type != "OUTPUT_MATERIAL"]:
        tree.nodes.remove(node)
    emission = tree.nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (*color, 1.0)
    emission.inputs["Strength"].default_value = strength
    output = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tree.links.new(emission.outputs["Emission"], output.inputs["Surface"])
    return material


def _add_mesh_object(name, vertices, faces, material):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(vertices, [], faces)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    obj.data.materials.append(material)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _add_point_light(name, location, watts, color=(1.0, 1.0, 1.0), radius=0.0):
    light = bpy.data.lights.new(name, type="POINT")
    light.energy = watts
    light.color = color
    light.shadow_soft_size = radius
    obj = bpy.data.objects.new(name, light)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def look_at_matrix(eye, target, up):
    """Camera-to-world matrix looking from eye to target (camera looks down its -Z)."""
    eye, target, up = Vector(eye), Vector(target), Vector(up)
    back = (eye - target).normalized()
    right = up.cross(back).normalized()
    true_up = back.cross(right)
    rotation = Matrix((right, true_up, back)).transposed()
    return Matrix.Translation(eye) @ rotation.to_4x4()


def _add_camera(eye, target, up, vertical_fov_degrees=None, lens=None):
    data = bpy.data.cameras.new("Camera")
    if vertical_fov_degrees is not None:
        data.sensor_fit = "VERTICAL"
        data.angle_y = math.radians(vertical_fov_degrees)
    if lens is not None:
        data.lens = lens
    obj = bpy.data.objects.new("Camera", data)
    obj.matrix_world = look_at_matrix(eye, target, up)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.scene.camera = obj
    return obj


def _set_world(color, strength=1.0):
    world = bpy.data.worlds.new("World")
    if world.node_tree is None:
        world.use_nodes = True
    background = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    background.inputs["Color"].default_value = (*color, 1.0)
    background.inputs["Strength"].default_value = strength
    world.color = color
    bpy.context.scene.world = world


def shade_smooth(obj):
    smooth = np.ones(len(obj.data.polygons), dtype=bool)
    obj.data.polygons.foreach_set("use_smooth", smooth)
    obj.data.update()


def render_to_pixels(scene, where):
    """Renders with write_still into a linear EXR and reads it back as (H, W, 4). `where`:
    the .exr to write, or a folder for render.exr."""
    path = where if where.suffix == ".exr" else where / "render.exr"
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


def _box(lower, upper):
    (x0, y0, z0), (x1, y1, z1) = lower, upper
    vertices = [(x, y, z) for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)]
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return vertices, faces


def _packed_image(name, pixels, non_color):
    """A float image of (H, W, 3) `pixels` (rows bottom-up), packed into the .blend."""
    height, width, _ = pixels.shape
    image = bpy.data.images.new(name, width, height, float_buffer=True)
    if non_color:
        image.colorspace_settings.name = "Non-Color"
    rgba = np.ones((height, width, 4), np.float32)
    rgba[..., :3] = pixels
    image.pixels.foreach_set(rgba.reshape(-1))
    image.pack()
    return image


def _tile_floor_material():
    """Glazed tiles in rough grout: one tile per UV unit, its colour, roughness and normal
    map (the grout's bevel) from images made here, so the demo shows textures on the Base
    Color, Roughness and Normal."""
    size, grout = 64, 4  # texels per tile, and of the grout on each side
    texel = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(texel, texel, indexing="xy")
    # Distance into the tile from its nearest edge, in tile units; the bevel slopes the
    # surface over the first `bevel` of it.
    edge = np.minimum(np.minimum(u, 1.0 - u), np.minimum(v, 1.0 - v))
    in_grout = edge < grout / size
    colour = np.where(in_grout[..., None], 0.32, np.array([0.72, 0.70, 0.64]))
    roughness = np.where(in_grout, 0.9, 0.25)
    bevel = 2.0 * grout / size
    # The tile rises toward its middle: near an edge its normal leans out, toward the grout.
    slope = np.clip((bevel - edge) / bevel, 0.0, 1.0) * 0.6 * ~in_grout
    du = np.where(np.abs(u - 0.5) > np.abs(v - 0.5), np.sign(0.5 - u), 0.0) * slope
    dv = np.where(np.abs(u - 0.5) <= np.abs(v - 0.5), np.sign(0.5 - v), 0.0) * slope
    normal = np.stack([-du, -dv, np.ones_like(u)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    material = _principled("Floor", (1.0, 1.0, 1.0), ior=1.5, specular_ior_level=0.5)
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    for name, pixels, socket, non_color in (
        ("Tile Colour", colour, bsdf.inputs["Base Color"], False),
        ("Tile Roughness", np.repeat(roughness[..., None], 3, axis=2), bsdf.inputs["Roughness"], True),
    ):
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = _packed_image(name, pixels.astype(np.float32), non_color)
        tree.links.new(node.outputs["Color"], socket)
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = _packed_image("Tile Normal", ((normal + 1.0) / 2.0).astype(np.float32), True)
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(node.outputs["Color"], normal_map.inputs["Color"])
    tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    return material


def build_demo_scene():
    """A room (a tiled floor, back and left wall, a mirror on the back wall), Suzanne (glossy
    plastic), a glass sphere, two point lights, a camera: camera, shadow and secondary
    rays all occur, and the floor's colour, roughness and normal come from textures."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    wall = _principled("Wall", (0.8, 0.76, 0.7))
    red = _principled("Red Wall", (0.7, 0.12, 0.1))
    floor = _add_mesh_object(
        "Floor", [(-4, -4, 0), (4, -4, 0), (4, 4, 0), (-4, 4, 0)], [(0, 1, 2, 3)], _tile_floor_material()
    )
    # Tiles of 0.8 m: 10 along each side.
    floor.data.uv_layers.new(name="UVMap").uv.foreach_set(
        "vector", np.array([(0, 0), (10, 0), (10, 10), (0, 10)], np.float32).reshape(-1)
    )
    _add_mesh_object("Back Wall", *_box((-4, 4, 0), (4, 4.1, 4)), wall)
    _add_mesh_object("Left Wall", *_box((-4.1, -4, 0), (-4, 4, 4)), red)
    mirror = _principled("Mirror", (0.92, 0.92, 0.92), metallic=1.0)
    _add_mesh_object("Mirror", *_box((-1.5, 3.95, 0.6), (3.5, 4.0, 3.2)), mirror)

    bpy.ops.mesh.primitive_monkey_add(size=1.6, location=(-1.3, 0.0, 1.0), rotation=(math.radians(-20), 0, 0))
    suzanne = bpy.context.active_object
    suzanne.name = "Suzanne"
    # An orange plastic: Blender's default specular layer over the base, a little glossier.
    plastic = _principled(
        "Suzanne", (0.8, 0.45, 0.1), ior=1.5, roughness=0.3, distribution="MULTI_GGX", specular_ior_level=0.5
    )
    suzanne.data.materials.append(plastic)
    subdivision = suzanne.modifiers.new("Subdivision", type="SUBSURF")
    subdivision.levels = subdivision.render_levels = 2
    shade_smooth(suzanne)

    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, segments=64, ring_count=32, location=(1.3, 0.0, 0.8))
    sphere = bpy.context.active_object
    sphere.name = "Sphere"
    sphere.data.materials.append(_principled("Glass", (0.9, 0.95, 1.0), transmission=1.0, ior=1.5))
    shade_smooth(sphere)

    _add_point_light("Key Light", (2.5, -2.5, 3.5), 600.0, (1.0, 0.95, 0.85))
    _add_point_light("Fill Light", (-2.5, -3.0, 2.5), 250.0, (0.8, 0.85, 1.0))
    _add_camera((0.0, -7.5, 2.2), (0.0, 0.0, 1.0), (0, 0, 1), lens=35.0)
    _set_world((0.05, 0.06, 0.08))
    scene.render.resolution_x, scene.render.resolution_y = 960, 540
    # Light crosses the glass sphere in two refractions and comes back from the mirror in
    # a third: 4 levels show the sphere clear, in the mirror too.
    scene.tandem.max_depth = 4
    return scene


def build_obj_scene(path, spec=None):
    """Imports an OBJ with its own axes kept (no axis conversion) and frames it."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.wm.obj_import(filepath=str(path), forward_axis="Y", up_axis="Z")
    objects = [o for o in scene.objects if o.type == "MESH"]
    if not objects:
        raise ValueError(f"{path}: no mesh objects were imported")
    corners = np.array([o.matrix_world @ Vector(c) for o in objects for c in o.bound_box])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))
    if spec is not None:
        view, light = spec.view, spec.light
    else:
        from .rays import View

        center = (lo + hi) / 2
        view = View(tuple(center + np.array([0.0, -1.2, 0.35]) * diagonal), tuple(center), (0, 0, 1))
        light = tuple(center + np.array([0.4, -0.6, 0.8]) * diagonal)
    _add_camera(view.eye, view.target, view.up, vertical_fov_degrees=view.vertical_fov_degrees)
    # Watts that give a mid-grey on a white wall a third of the diagonal away:
    # L = albedo/pi * P/(4 pi) / d^2  =>  P = 0.5 * 4 pi^2 d^2 / 0.8.
    distance = diagonal / 3.0
    _add_point_light("Light", light, 0.5 * 4 * math.pi**2 * distance**2 / 0.8)
    _set_world((0.02, 0.02, 0.025))
    scene.render.resolution_x, scene.render.resolution_y = 800, 800
    return scene


def load_render_scene(name_or_path, scenes_dir=None):
    """Returns the scene to render for a built-in name, an .obj or a .blend path."""
    if name_or_path == "demo":
        return build_demo_scene()
    if name_or_path in SCENES:
        path = scene_path(name_or_path, scenes_dir)
        if not path.exists():
            raise FileNotFoundError(f"scene '{name_or_path}' needs {path}")
        return build_obj_scene(path, SCENES[name_or_path])
    path = Path(name_or_path)
    if not path.exists():
        raise FileNotFoundError(f"no such scene file: {path}")
    if path.suffix.lower() == ".blend":
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
        return bpy.context.scene
    if path.suffix.lower() == ".obj":
        return build_obj_scene(path)
    raise ValueError(f"unsupported scene file type '{path.suffix}' (use .blend, .obj or a built-in name)")
