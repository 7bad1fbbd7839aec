"""Export of the evaluated depsgraph into the flat numpy arrays the native core takes."""

from dataclasses import dataclass, field

import numpy as np

from .camera import CameraExport, export_camera
from .errors import ExportError
from .lights import LightsExport, export_lights
from .materials import MaterialTable
from .mesh import NON_FINITE_REASON, MeshExport, export_meshes, name_list
from .world import export_world_color

__all__ = ["ExportError", "SceneExport", "export_scene"]


@dataclass
class SceneExport:
    mesh: MeshExport
    materials: MaterialTable
    lights: LightsExport
    camera: CameraExport
    world_color: np.ndarray
    warnings: list = field(default_factory=list)


def export_scene(depsgraph, width, height):
    """Exports everything the renderer needs from the evaluated depsgraph."""
    scene = depsgraph.scene
    warnings = []
    camera = export_camera(scene, width, height)
    materials = MaterialTable(warnings)
    mesh = export_meshes(depsgraph, materials, warnings)
    if mesh.triangle_count == 0:
        raise ExportError(_nothing_to_render(mesh))
    lights = export_lights(depsgraph, warnings)
    return SceneExport(mesh, materials, lights, camera, export_world_color(scene), warnings)


def _nothing_to_render(mesh):
    """Why no triangle was exported: the objects that were there but left out, if any."""
    reasons = []
    if mesh.faceless:
        reasons.append(f"{name_list(mesh.faceless)} {'has' if len(mesh.faceless) == 1 else 'have'} no faces")
    if mesh.non_finite:
        reasons.append(f"{name_list(mesh.non_finite)} left out for {NON_FINITE_REASON}")
    detail = f" ({'; '.join(reasons)})" if reasons else ""
    return f"nothing to render: the scene has no visible mesh geometry with faces{detail}"
