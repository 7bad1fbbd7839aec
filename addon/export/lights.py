"""Lights in Cycles' units. Point lights: radiant intensity P / (4 pi) W/sr times colour."""

import math
from dataclasses import dataclass

import numpy as np

from .mesh import name_list


@dataclass
class LightsExport:
    positions: np.ndarray  # (L, 3) float32
    intensities: np.ndarray  # (L, 3) float32, W/sr per channel
    cast_shadow: np.ndarray  # (L,) bool

    @property
    def count(self):
        return int(self.positions.shape[0])


def export_lights(depsgraph, warnings):
    positions, intensities, shadows = [], [], []
    unsupported = set()
    non_finite = {}  # an ordered set of light names
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type != "LIGHT":
            continue
        light = obj.data
        if light.type != "POINT":
            unsupported.add(light.type)
            continue
        matrix = np.array(inst.matrix_world, dtype=np.float64)
        intensity = np.array(light.color[:3]) * (light.energy / (4.0 * math.pi))
        if not (np.isfinite(matrix[:3, 3]).all() and np.isfinite(intensity).all()):
            # The native core rejects the whole render for one such light: leave it out instead.
            non_finite[obj.name] = None
            continue
        positions.append(matrix[:3, 3])
        intensities.append(intensity)
        shadows.append(bool(getattr(light, "use_shadow", True)))
    for kind in sorted(unsupported):
        warnings.append(f"{kind.lower()} lights are not supported yet and were left out")
    if non_finite:
        warnings.append(f"left out lights with a NaN or infinite position or power: {name_list(non_finite)}")
    return LightsExport(
        np.array(positions, dtype=np.float32).reshape(-1, 3),
        np.array(intensities, dtype=np.float32).reshape(-1, 3),
        np.array(shadows, dtype=bool),
    )
