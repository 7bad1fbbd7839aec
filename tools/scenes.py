"""The benchmark and render scenes: shared research meshes (from ../shared/scenes) with a
fixed view and light each, plus the built-in procedural `demo` room."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .obj import ObjMesh, load_obj
from .rays import View

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENES_DIR = ROOT.parent / "shared" / "scenes"


def point_lights(positions, intensities, cast_shadow=None):
    """RenderJob's `lights` dict for point lights of size 0: positions (L, 3), intensities
    (L, 3) in W/sr, cast_shadow (L,) (default: all cast shadows)."""
    positions = np.asarray(positions, np.float32).reshape(-1, 3)
    count = len(positions)
    return {
        "type": ["point"] * count,
        "position": positions,
        "color": np.asarray(intensities, np.float32).reshape(-1, 3),
        "cast_shadow": np.ones(count, bool) if cast_shadow is None else np.asarray(cast_shadow, bool),
    }


@dataclass
class SceneSpec:
    name: str
    file: str | None  # OBJ file in the scenes folder; None for procedural scenes
    view: View
    light: tuple  # point light position, in the mesh's own coordinates


SCENES = {
    "conference": SceneSpec(
        "conference",
        "conference.obj",
        View(eye=(-300.0, 350.0, -700.0), target=(700.0, 100.0, 100.0), up=(0, 1, 0), vertical_fov_degrees=60),
        light=(300.0, 600.0, -200.0),
    ),
    "sibenik": SceneSpec(
        "sibenik",
        "sibenik.obj",
        View(eye=(-17.0, -11.0, 0.0), target=(10.0, -6.0, 0.0), up=(0, 1, 0), vertical_fov_degrees=70),
        light=(0.0, -6.0, 0.0),
    ),
    "bunny": SceneSpec(
        "bunny",
        "stanford-bunny.obj",
        View(eye=(-0.02, 0.13, 0.32), target=(-0.017, 0.11, 0.0), up=(0, 1, 0), vertical_fov_degrees=40),
        light=(0.2, 0.4, 0.3),
    ),
    "cornell": SceneSpec(
        "cornell",
        "cornell_box.obj",
        View(eye=(278.0, 273.0, -800.0), target=(278.0, 273.0, 0.0), up=(0, 1, 0), vertical_fov_degrees=39.3),
        light=(278.0, 540.0, 279.5),
    ),
    "demo": SceneSpec(
        "demo",
        None,
        View(eye=(0.0, -7.5, 2.2), target=(0.0, 0.0, 1.0), up=(0, 0, 1), vertical_fov_degrees=50),
        light=(2.0, -2.0, 3.5),
    ),
}


def uv_sphere(center, radius, rings=32, segments=64):
    """A closed, indexed UV sphere (poles shared), z up."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring_vertices = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    vertices = np.concatenate([[[0, 0, 1]], ring_vertices, [[0, 0, -1]]]) * radius + np.asarray(center)
    south = len(vertices) - 1
    tris = []
    for j in range(segments):
        tris.append((0, 1 + j, 1 + (j + 1) % segments))
    for i in range(rings - 3):
        for j in range(segments):
            a = 1 + i * segments + j
            b = 1 + i * segments + (j + 1) % segments
            c = a + segments
            d = b + segments
            tris += [(a, c, b), (b, c, d)]
    last = 1 + (rings - 3) * segments
    for j in range(segments):
        tris.append((last + j, south, last + (j + 1) % segments))
    return vertices.astype(np.float32), np.array(tris, dtype=np.uint32)


def grid(n=64, size=10.0, z=0.0, jitter=0.0, rng=None):
    """An indexed n x n quad grid in the z plane, two triangles per quad."""
    xs = np.linspace(-size, size, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    zz = np.full_like(x, z)
    if jitter and rng is not None:
        zz = zz + rng.uniform(-jitter, jitter, zz.shape)
    vertices = np.stack([x, y, zz], axis=-1).reshape(-1, 3).astype(np.float32)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).reshape(-1)
    b, c, d = a + 1, a + n + 1, a + n + 2
    tris = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    return vertices, tris.astype(np.uint32)


def box(lower, upper):
    """An axis-aligned box as 12 triangles over 8 shared vertices."""
    lo, hi = np.asarray(lower, np.float32), np.asarray(upper, np.float32)
    corners = np.array([[(hi if (k >> a) & 1 else lo)[a] for a in range(3)] for k in range(8)], np.float32)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = [(q[0], q[1], q[2]) for q in quads] + [(q[0], q[2], q[3]) for q in quads]
    return corners, np.array(tris, dtype=np.uint32)


def merge(parts):
    vertices, indices, offset = [], [], 0
    for v, f in parts:
        vertices.append(v)
        indices.append(f + offset)
        offset += len(v)
    return np.concatenate(vertices), np.concatenate(indices)


def demo_mesh():
    """Geometry of the procedural demo room for benchmarks (Blender builds its own)."""
    v, f = merge(
        [
            box((-4, -4, -0.1), (4, 4, 0)),
            box((-4, 4, 0), (4, 4.1, 4)),
            box((-4.1, -4, 0), (-4, 4, 4)),
            uv_sphere((1.3, 0.0, 0.8), 0.8, 48, 96),
            box((-2.0, -0.6, 0.0), (-0.6, 0.8, 1.4)),
        ]
    )
    return ObjMesh(v, f, np.zeros(len(f), np.int32), ["<default>"])


def scene_path(name, scenes_dir=None):
    spec = SCENES[name]
    return Path(scenes_dir or DEFAULT_SCENES_DIR) / spec.file


def load_scene(name_or_path, scenes_dir=None):
    """Returns (spec, mesh). Raises FileNotFoundError if the shared scenes are absent."""
    if name_or_path in SCENES:
        spec = SCENES[name_or_path]
        if spec.file is None:
            return spec, demo_mesh()
        path = scene_path(name_or_path, scenes_dir)
        if not path.exists():
            raise FileNotFoundError(f"scene '{name_or_path}' needs {path} (the shared scenes folder)")
        return spec, load_obj(path)
    path = Path(name_or_path)
    mesh = load_obj(path)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    center, size = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    view = View(eye=tuple(center + np.array([0.0, 0.25, 1.2]) * size), target=tuple(center), up=(0, 1, 0))
    spec = SceneSpec(path.stem, str(path), view, tuple(center + np.array([0.3, 0.8, 0.5]) * size))
    return spec, mesh
