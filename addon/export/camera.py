"""The active camera as a view window, following Blender's viewplane computation
(sensor fit, lens, shift, orthographic scale) so framing matches Cycles exactly."""

from dataclasses import dataclass

import numpy as np

from .errors import ExportError


@dataclass
class CameraExport:
    position: np.ndarray
    right: np.ndarray
    up: np.ndarray
    back: np.ndarray
    window: tuple  # (x0, x1, y0, y1) at distance 1, or in world units when orthographic
    orthographic: bool
    clip_start: float
    clip_end: float

    def as_dict(self):
        return {
            "position": self.position,
            "right": self.right,
            "up": self.up,
            "back": self.back,
            "window": np.array(self.window, dtype=np.float32),
            "orthographic": self.orthographic,
            "clip_start": self.clip_start,
            "clip_end": self.clip_end,
        }


def _sensor_fit(cam, aspect_width, aspect_height):
    if cam.sensor_fit == "AUTO":
        return "HORIZONTAL" if aspect_width >= aspect_height else "VERTICAL"
    return cam.sensor_fit


def view_window(cam, width, height, pixel_aspect_x=1.0, pixel_aspect_y=1.0):
    """Window of the view plane, as Blender's BKE_camera_params_compute_viewplane."""
    ycor = pixel_aspect_y / pixel_aspect_x
    fit = _sensor_fit(cam, pixel_aspect_x * width, pixel_aspect_y * height)
    if cam.type == "ORTHO":
        size = cam.ortho_scale
    else:
        sensor = cam.sensor_height if cam.sensor_fit == "VERTICAL" else cam.sensor_width
        size = sensor / cam.lens
    viewfac = width if fit == "HORIZONTAL" else ycor * height
    pixsize = size / viewfac
    dx = cam.shift_x * viewfac
    dy = cam.shift_y * viewfac
    x0, x1 = -0.5 * width + dx, 0.5 * width + dx
    y0, y1 = -0.5 * ycor * height + dy, 0.5 * ycor * height + dy
    return (x0 * pixsize, x1 * pixsize, y0 * pixsize, y1 * pixsize)


def export_camera(scene, width, height):
    camera_object = scene.camera
    if camera_object is None:
        raise ExportError("no active camera: set one in Scene Properties > Camera")
    cam = camera_object.data
    if cam.type == "PANO":
        raise ExportError("panoramic cameras are not supported yet")
    matrix = np.array(camera_object.matrix_world, dtype=np.float64)
    axes = matrix[:3, :3]
    lengths = np.linalg.norm(axes, axis=0)
    if np.any(lengths == 0) or not np.all(np.isfinite(matrix)):
        raise ExportError(
            f"camera '{camera_object.name}' has a degenerate transform (a zero scale or a NaN or infinite entry)"
        )
    axes = axes / lengths
    render = scene.render
    window = view_window(cam, width, height, render.pixel_aspect_x, render.pixel_aspect_y)
    return CameraExport(
        position=matrix[:3, 3].astype(np.float32),
        right=axes[:, 0].astype(np.float32),
        up=axes[:, 1].astype(np.float32),
        back=axes[:, 2].astype(np.float32),
        window=window,
        orthographic=cam.type == "ORTHO",
        clip_start=float(cam.clip_start),
        clip_end=float(cam.clip_end),
    )
