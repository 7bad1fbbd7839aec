"""The 3D view's camera, from its matrices, as the CameraExport the final render uses.

``region_data`` (a RegionView3D) holds ``view_matrix`` (world to view) and
``window_matrix`` (the projection of the whole region). Blender builds the projection with
``perspective_m4`` / ``orthographic_m4`` from the view plane it computes for the region,
lens, sensor fit and shift included, and, when looking through the camera, the camera
zoom and offset (``view_camera_zoom``, ``view_camera_offset``) too. So the view window at
distance 1 and the clip range read back from it are exactly what the region shows, in
every view mode: user perspective, user orthographic and camera view alike.
"""

import numpy as np

from .camera import CameraExport
from .errors import ExportError


def _matrix(value, name):
    matrix = np.array(value, dtype=np.float64)
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        raise ExportError(f"the 3D view's {name} is not a finite 4x4 matrix")
    return matrix


def is_orthographic(window_matrix):
    """Whether a projection matrix is orthographic (its last row is 0 0 0 1)."""
    return bool(abs(window_matrix[3, 3]) > 0.5 and abs(window_matrix[3, 2]) < 0.5)


def window_and_clip(window_matrix):
    """(x0, x1, y0, y1) and (near, far) of a perspective_m4 / orthographic_m4 projection:
    the window at distance 1 (perspective) or in view units (orthographic)."""
    p = window_matrix
    if is_orthographic(p):
        # x_ndc = p00 x + p03: x = (+-1 - p03) / p00; z_ndc = p22 z + p23 at z = -near, -far.
        x0, x1 = (-1.0 - p[0, 3]) / p[0, 0], (1.0 - p[0, 3]) / p[0, 0]
        y0, y1 = (-1.0 - p[1, 3]) / p[1, 1], (1.0 - p[1, 3]) / p[1, 1]
        near, far = (p[2, 3] + 1.0) / p[2, 2], (p[2, 3] - 1.0) / p[2, 2]
    else:
        # x_ndc = (p00 x + p02 z) / -z: at z = -1 the window is (p02 +- 1) / p00.
        x0, x1 = (p[0, 2] - 1.0) / p[0, 0], (p[0, 2] + 1.0) / p[0, 0]
        y0, y1 = (p[1, 2] - 1.0) / p[1, 1], (p[1, 2] + 1.0) / p[1, 1]
        near, far = p[2, 3] / (p[2, 2] - 1.0), p[2, 3] / (p[2, 2] + 1.0)
    return (x0, x1, y0, y1), (near, far)


def viewport_camera(region_data, clip=None):
    """CameraExport of what a 3D view region shows (its whole area: in camera view that
    includes the passepartout around the camera frame). `clip`: the (start, end) the
    projection was built with, if known (see view_clip): read back from a float32
    perspective matrix, the far end is only good to about 1e-3 with a near end of 0.01."""
    view = _matrix(region_data.view_matrix, "view matrix")
    window = _matrix(region_data.window_matrix, "window matrix")
    try:
        to_world = np.linalg.inv(view)
    except np.linalg.LinAlgError:
        raise ExportError("the 3D view's view matrix is singular") from None
    axes = to_world[:3, :3]
    lengths = np.linalg.norm(axes, axis=0)
    if not np.all(lengths > 0):
        raise ExportError("the 3D view's view matrix is degenerate")
    axes = axes / lengths
    position = to_world[:3, 3].copy()
    (x0, x1, y0, y1), (near, far) = window_and_clip(window)
    orthographic = is_orthographic(window)
    if not (x1 > x0 and y1 > y0 and far > near and np.isfinite([x0, x1, y0, y1, near, far]).all()):
        raise ExportError("the 3D view's projection is degenerate")
    if orthographic:
        # Orthographic views clip from behind the view point (Blender: -clip_end / 2); rays
        # are parallel, so start them that far back at t = 0 instead.
        position += axes[:, 2] * -min(near, 0.0)
        near, far = max(near, 0.0), far - min(near, 0.0)
    else:
        if clip is not None:
            near, far = float(clip[0]), float(clip[1])
        if not (near > 0 and far > near):
            raise ExportError("the 3D view's perspective projection has no positive near clip distance")
    return CameraExport(
        position=position.astype(np.float32),
        right=axes[:, 0].astype(np.float32),
        up=axes[:, 1].astype(np.float32),
        back=axes[:, 2].astype(np.float32),
        window=(float(x0), float(x1), float(y0), float(y1)),
        orthographic=orthographic,
        clip_start=float(near),
        clip_end=float(far),
    )


def view_clip(region_data, space, scene):
    """The clip range a perspective 3D view projects with: the camera's when looking
    through it (the view's local camera or the scene's), else the view's own
    (SpaceView3D clip_start / clip_end); None if unknown."""
    if getattr(region_data, "view_perspective", None) == "CAMERA":
        camera = scene.camera
        if getattr(space, "use_local_camera", False) and getattr(space, "camera", None) is not None:
            camera = space.camera
        if camera is not None and camera.type == "CAMERA":
            return (camera.data.clip_start, camera.data.clip_end)
        return None
    if space is not None and hasattr(space, "clip_start"):
        return (space.clip_start, space.clip_end)
    return None


def camera_key(camera):
    """A hashable value that differs exactly when two CameraExports render differently."""
    return (
        camera.position.tobytes(),
        camera.right.tobytes(),
        camera.up.tobytes(),
        camera.back.tobytes(),
        tuple(np.float32(v).item() for v in camera.window),
        camera.orthographic,
        np.float32(camera.clip_start).item(),
        np.float32(camera.clip_end).item(),
    )
