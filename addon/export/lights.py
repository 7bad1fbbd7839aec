"""Lights in Cycles' units and conventions (Blender's intern/cycles/blender/light.cpp and
scene/light.cpp), as RenderJob's `lights` dict.

Power P = colour (times the blackbody colour when 'use temperature' is on) * energy *
2^exposure. With 'normalize' on (Blender's default):
  point, spot: radiant intensity P / (4 pi) W/sr, the spot cone masking it without
               concentrating it; a radius r makes it a disk facing the shaded point ('soft
               falloff', the default) or a sphere, of radiance I / (pi r^2);
  sun:         irradiance P W/m^2; an angle makes it a disk of directions;
  area:        radiance P / (pi A) on the side it faces (local -Z), A its area with the
               object's scale (disk and ellipse: pi/4 of the box): a Lambertian emitter
               of power P. (Cycles before Blender 4 used P / (4 A); kernel/light/area.h
               now has eval_fac = invarea / pi, and Cycles 5.0 renders that, measured in
               tests/test_lights_cycles.py.)
With 'normalize' off the power no longer spreads over the light's size (Cycles' invarea = 1).
"""

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from .mesh import name_list

# The scattering a light may light, by Cycles' ray visibility flags (visible_<kind>).
SCATTERING = ("diffuse", "glossy", "transmission")

# Cycles' area light spread of 180 degrees: no attenuation; a narrower spread is not modelled.
FULL_SPREAD = math.pi


@dataclass
class LightsExport:
    types: list = field(default_factory=list)  # 'point', 'spot', 'sun', 'area'
    positions: list = field(default_factory=list)
    directions: list = field(default_factory=list)  # the way the light shines (local -Z)
    axes_u: list = field(default_factory=list)  # local X (area lights)
    colors: list = field(default_factory=list)  # W/sr, W/m^2 or W/(m^2 sr) per channel, by type
    radii: list = field(default_factory=list)
    spheres: list = field(default_factory=list)
    spot_sizes: list = field(default_factory=list)
    spot_blends: list = field(default_factory=list)
    angles: list = field(default_factory=list)
    sizes: list = field(default_factory=list)  # (size along local X, along local Y), scaled
    ellipses: list = field(default_factory=list)
    cast_shadow: list = field(default_factory=list)
    # Cycles' ray visibility: the scattering each light lights.
    lights_diffuse: list = field(default_factory=list)
    lights_glossy: list = field(default_factory=list)
    lights_transmission: list = field(default_factory=list)
    seen_by_camera: list = field(default_factory=list)
    mis: list = field(default_factory=list)  # Cycles' Multiple Importance

    @property
    def count(self):
        return len(self.types)

    def arrays(self):
        """RenderJob's `lights` argument."""

        def rows(values, width):
            return np.array(values, np.float32).reshape(-1, width)

        return {
            "type": list(self.types),
            "position": rows(self.positions, 3),
            "direction": rows(self.directions, 3),
            "axis_u": rows(self.axes_u, 3),
            "color": rows(self.colors, 3),
            "radius": np.array(self.radii, np.float32),
            "sphere": np.array(self.spheres, bool),
            "spot_size": np.array(self.spot_sizes, np.float32),
            "spot_blend": np.array(self.spot_blends, np.float32),
            "angle": np.array(self.angles, np.float32),
            "size": rows(self.sizes, 2),
            "ellipse": np.array(self.ellipses, bool),
            "cast_shadow": np.array(self.cast_shadow, bool),
            "diffuse": np.array(self.lights_diffuse, bool),
            "glossy": np.array(self.lights_glossy, bool),
            "transmission": np.array(self.lights_transmission, bool),
            "camera": np.array(self.seen_by_camera, bool),
            "mis": np.array(self.mis, bool),
        }


def light_power(light):
    """Cycles' light strength: colour * energy * 2^exposure, times the blackbody colour."""
    color = np.array(light.color[:3], np.float64)
    if getattr(light, "use_temperature", False):
        color = color * np.array(light.temperature_color[:3], np.float64)
    return color * (light.energy * 2.0 ** getattr(light, "exposure", 0.0))


def _is_default_light_tree(tree):
    """Whether a light's node tree is the one Blender makes (a white Emission of strength 1
    into the Light Output), which changes nothing: Blender 5.1 gives every light one."""
    nodes = list(tree.nodes)
    if sorted(n.bl_idname for n in nodes) != ["ShaderNodeEmission", "ShaderNodeOutputLight"]:
        return False
    emission = next(n for n in nodes if n.bl_idname == "ShaderNodeEmission")
    if any(socket.is_linked for socket in emission.inputs):
        return False
    color = tuple(emission.inputs["Color"].default_value)[:3]
    links = list(tree.links)
    return (
        color == (1.0, 1.0, 1.0)
        and emission.inputs["Strength"].default_value == 1.0
        and len(links) == 1
        and links[0].from_node == emission
        and links[0].to_node.bl_idname == "ShaderNodeOutputLight"
        and links[0].to_socket.name == "Surface"
    )


def _uses_light_nodes(light):
    """Whether the light's node tree changes its light (Blender 5.0: only with use_nodes on;
    5.1 deprecates use_nodes, every light has a tree)."""
    tree = getattr(light, "node_tree", None)
    if tree is None:
        return False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        if not getattr(light, "use_nodes", True):
            return False
    return not _is_default_light_tree(tree)


def _notes(light, obj, notes):
    """What a light sets that Tandem leaves out, as (what, light name) pairs."""
    if _uses_light_nodes(light):
        notes.append(("light node trees (using colour and power only)", light.name))
    linking = getattr(obj, "light_linking", None)
    if linking is not None and (linking.receiver_collection is not None or linking.blocker_collection is not None):
        notes.append(("light linking", obj.name))
    if light.type == "SPOT" and getattr(light, "use_square", False):
        notes.append(("square spot cones (rendered round)", light.name))
    if light.type == "AREA" and float(getattr(light, "spread", FULL_SPREAD)) < FULL_SPREAD - 1e-6:
        notes.append(("area light spread below 180 degrees", light.name))


def export_lights(depsgraph, warnings):
    out = LightsExport()
    notes = []  # (what is not modelled, name)
    non_finite = {}  # an ordered set of light names
    portals = {}
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type != "LIGHT":
            continue
        light = obj.data
        if light.type not in ("POINT", "SPOT", "SUN", "AREA"):
            notes.append((f"{light.type.lower()} lights", light.name))
            continue
        cycles = getattr(light, "cycles", None)
        if light.type == "AREA" and cycles is not None and getattr(cycles, "is_portal", False):
            portals[obj.name] = None  # a portal guides world sampling: it emits nothing itself
            continue
        visibility = tuple(bool(getattr(obj, f"visible_{kind}", True)) for kind in SCATTERING)
        if not any(visibility) and not getattr(obj, "visible_camera", False):
            continue  # Cycles: the light lights no surface and nothing sees it
        matrix = np.array(inst.matrix_world, dtype=np.float64)
        position = matrix[:3, 3]
        axis_x, axis_y, axis_z = matrix[:3, 0], matrix[:3, 1], matrix[:3, 2]
        power = light_power(light)
        normalize = bool(getattr(light, "normalize", True))
        radius, spot_size, spot_blend, angle, size, ellipse = 0.0, math.pi / 4, 0.15, 0.0, (1.0, 1.0), False
        if light.type in ("POINT", "SPOT"):
            radius = float(light.shadow_soft_size)
            if normalize:
                color = power / (4.0 * math.pi)
            else:  # Cycles: radiance P / pi on the light's disk or sphere, P / pi W/sr when it has no size
                color = power * (radius * radius if radius > 0.0 else 1.0 / math.pi)
            if light.type == "SPOT":
                spot_size, spot_blend = float(light.spot_size), float(light.spot_blend)
                scale = np.linalg.norm(matrix[:3, :3], axis=0)
                if np.isfinite(scale).all() and np.ptp(scale) > 1e-4 * scale.max():
                    notes.append(("non-uniformly scaled spot cones (rendered round)", obj.name))
            kind = light.type.lower()
        elif light.type == "SUN":
            angle = float(light.angle)
            half = 0.5 * angle
            color = power * (1.0 if normalize or half == 0.0 else math.pi * math.sin(half) ** 2)
            kind = "sun"
        else:
            ellipse = light.shape in ("DISK", "ELLIPSE")
            size_y = light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size
            size = (light.size * np.linalg.norm(axis_x), size_y * np.linalg.norm(axis_y))
            area = size[0] * size[1] * (math.pi / 4 if ellipse else 1.0)
            if not area > 0.0:
                continue  # Cycles: an area light of size zero does not contribute
            color = power / (math.pi * area if normalize else math.pi)
            kind = "area"
        direction = -axis_z
        values = np.concatenate([position, direction, axis_x, color, size])
        if not np.isfinite(values).all():
            # The native core rejects the whole render for one such light: leave it out instead.
            non_finite[obj.name] = None
            continue
        if kind != "point" and not np.linalg.norm(direction) > 0.0:
            non_finite[obj.name] = None
            continue
        if kind == "area" and not np.linalg.norm(np.cross(axis_x, axis_z)) > 1e-6 * np.linalg.norm(axis_x):
            non_finite[obj.name] = None
            continue
        _notes(light, obj, notes)
        out.types.append(kind)
        out.positions.append(position)
        out.directions.append(direction)
        out.axes_u.append(axis_x)
        out.colors.append(np.maximum(color, 0.0))
        out.radii.append(max(radius, 0.0))
        out.spheres.append(not bool(getattr(light, "use_soft_falloff", True)))
        out.spot_sizes.append(min(max(spot_size, 1e-6), math.pi))
        out.spot_blends.append(min(max(spot_blend, 0.0), 1.0))
        out.angles.append(min(max(angle, 0.0), math.pi))
        out.sizes.append(size)
        out.ellipses.append(ellipse)
        out.cast_shadow.append(bool(getattr(light, "use_shadow", True)))
        out.lights_diffuse.append(visibility[0])
        out.lights_glossy.append(visibility[1])
        out.lights_transmission.append(visibility[2])
        out.seen_by_camera.append(bool(getattr(obj, "visible_camera", False)))
        out.mis.append(bool(getattr(cycles, "use_multiple_importance_sampling", True)))
    by_note = {}
    for what, name in notes:
        by_note.setdefault(what, {})[name] = None
    for what, names in by_note.items():
        warnings.append(f"not modelled, left out: {what}: {name_list(names)}")
    if portals:
        warnings.append(f"light portals are not supported and were left out: {name_list(portals)}")
    if non_finite:
        warnings.append(f"left out lights with a NaN or infinite position, direction or power: {name_list(non_finite)}")
    return out
