"""World-space triangles of every visible mesh instance, read with ``foreach_get``."""

from dataclasses import dataclass

import numpy as np

# Object types that evaluate to a mesh.
GEOMETRY_TYPES = frozenset({"MESH", "CURVE", "SURFACE", "META", "FONT"})
# The native core rejects a scene with a vertex coordinate beyond this (kMaxCoordinate).
MAX_COORDINATE = 1e30
# Why an object instance is left out, in reports.
NON_FINITE_REASON = "a NaN or infinite transform, or vertices beyond 1e30"


@dataclass
class LocalMesh:
    """Triangles of one evaluated mesh in its own space; shared by all its instances."""

    vertices: np.ndarray  # (V, 3) float32
    triangles: np.ndarray  # (T, 3) uint32
    slot_index: np.ndarray  # (T,) material slot of each triangle
    corner_normals: np.ndarray  # (3T, 3) float32: shading normal at each triangle corner
    smooth: np.ndarray  # (T,) bool: the triangle's face is shaded smooth
    corner_uvs: np.ndarray | None = None  # (3T, 2) float32 when a texture needs them
    # (3T, 4) float32 when a normal map needs them: MikkTSpace tangent, bitangent sign
    corner_tangents: np.ndarray | None = None
    # The mesh's texture space (location, size: the half extent), which Generated
    # coordinates map to [0, 1] (Blender's auto texture space: the bounds).
    texspace: tuple = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))

    def corner_coordinates(self, kind, undeformed=None):
        """(3T, 3) float32 corner coordinates of `kind`: "object" (the mesh's own space) or
        "generated" ((p - location) / (2 size) + 1/2 of the `undeformed` vertices where
        given, as Cycles makes them from the texture space; 1/2 along an axis of size 0)."""
        source = undeformed if kind == "generated" and undeformed is not None else self.vertices
        corners = source[self.triangles.reshape(-1)].astype(np.float64)
        if kind == "generated":
            location, size = (np.asarray(v, np.float64) for v in self.texspace)
            scale = np.divide(0.5, size, out=np.zeros(3), where=size != 0.0)
            corners = (corners - location) * scale + 0.5
        return corners.astype(np.float32)


@dataclass
class MeshExport:
    vertices: np.ndarray  # (N, 3) float32, world space
    indices: np.ndarray  # (M, 3) uint32
    triangle_material: np.ndarray  # (M,) uint32 into the material table
    corner_normals: np.ndarray  # (3M, 3) float32, world space (Blender's smooth/flat/custom normals)
    # (M,) float32: each smooth triangle's object's shadow terminator Geometry Offset (0: flat)
    terminator_offset: np.ndarray
    instances: int
    unique_meshes: int
    faceless: tuple = ()  # names of visible mesh objects with no faces (only vertices or edges)
    non_finite: tuple = ()  # names of objects left out: NaN or infinite transform, or vertices beyond 1e30
    corner_uvs: np.ndarray | None = None  # (3M, 2) float32, only when a material has a texture
    # (3M, 3) float32, only when a texture reads Generated or Object coordinates
    corner_coords: np.ndarray | None = None
    # (3M, 6) float32, world space (tangent, bitangent; normal_map.h), only when a material
    # has a normal map
    corner_tangents: np.ndarray | None = None

    @property
    def triangle_count(self):
        return int(self.indices.shape[0])

    @property
    def nbytes(self):
        """Memory of the exported arrays handed to the native core."""
        arrays = (
            self.vertices,
            self.indices,
            self.triangle_material,
            self.corner_normals,
            self.terminator_offset,
            self.corner_uvs,
            self.corner_tangents,
            self.corner_coords,
        )
        return sum(a.nbytes for a in arrays if a is not None)


def _read_corner_uvs(mesh, uv_map, corners, owner, warnings):
    """UVs at the triangle corners from `uv_map` ("" = the active render map)."""
    layers = mesh.uv_layers
    layer = layers.get(uv_map) if uv_map else next((uv for uv in layers if uv.active_render), None)
    if layer is None:
        wanted = f"UV map '{uv_map}'" if uv_map else "a UV map"
        warnings.append(f"object '{owner}' has no {wanted} for its texture: the texture is read at UV (0, 0)")
        return np.zeros((len(corners), 2), np.float32)
    loop_uvs = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    layer.uv.foreach_get("vector", loop_uvs)
    return loop_uvs.reshape(-1, 2)[corners] if len(corners) else np.zeros((0, 2), np.float32)


def _read_corner_tangents(mesh, tangent_map, corners, owner, warnings):
    """MikkTSpace tangents and bitangent signs at the triangle corners, of `tangent_map`
    ("" = the active render map), as Cycles computes them for its normal maps; None (with a
    warning) where the mesh has no such map or faces of more than four corners."""
    layers = mesh.uv_layers
    layer = layers.get(tangent_map) if tangent_map else next((uv for uv in layers if uv.active_render), None)
    if layer is None:
        wanted = f"UV map '{tangent_map}'" if tangent_map else "a UV map"
        warnings.append(f"object '{owner}' has no {wanted} for its normal map's tangents: the normal map is left out")
        return None
    try:
        mesh.calc_tangents(uvmap=layer.name)
    except RuntimeError as error:  # n-gons: MikkTSpace takes triangles and quads only
        warnings.append(f"object '{owner}': no tangents for its normal map ({error}); the normal map is left out")
        return None
    loop_count = len(mesh.loops)
    tangents = np.empty(loop_count * 3, dtype=np.float32)
    mesh.loops.foreach_get("tangent", tangents)
    signs = np.empty(loop_count, dtype=np.float32)
    mesh.loops.foreach_get("bitangent_sign", signs)
    mesh.free_tangents()
    rows = np.concatenate([tangents.reshape(-1, 3), np.where(signs < 0, -1.0, 1.0).astype(np.float32)[:, None]], 1)
    return rows[corners] if len(corners) else np.zeros((0, 4), np.float32)


def _read_local_mesh(obj, uv_map=None, warnings=None, tangent_map=None):
    """The evaluated mesh of `obj`; with corner UVs from `uv_map` when it is not None, and
    corner tangents of `tangent_map` when that is not None."""
    mesh = obj.to_mesh()
    try:
        vertex_count = len(mesh.vertices)
        tri_count = len(mesh.loop_triangles)
        vertices = np.empty(vertex_count * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", vertices)
        triangles = np.empty(tri_count * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", triangles)
        slots = np.empty(tri_count, dtype=np.int32)
        mesh.loop_triangles.foreach_get("material_index", slots)
        smooth = np.empty(tri_count, dtype=bool)
        mesh.loop_triangles.foreach_get("use_smooth", smooth)
        # Corner normals carry smooth shading, flat faces, sharp edges and custom normals.
        corners = np.empty(tri_count * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("loops", corners)
        loop_normals = np.empty(len(mesh.corner_normals) * 3, dtype=np.float32)
        mesh.corner_normals.foreach_get("vector", loop_normals)
        corner_normals = loop_normals.reshape(-1, 3)[corners] if len(corners) else np.zeros((0, 3), np.float32)
        uvs = None if uv_map is None else _read_corner_uvs(mesh, uv_map, corners, obj.name, warnings)
        tangents = None
        if tangent_map is not None:
            tangents = _read_corner_tangents(mesh, tangent_map, corners, obj.name, warnings)
        texspace = (tuple(mesh.texspace_location), tuple(mesh.texspace_size))
    finally:
        obj.to_mesh_clear()
    triangles = triangles.reshape(-1, 3).astype(np.uint32)
    return LocalMesh(vertices.reshape(-1, 3), triangles, slots, corner_normals, smooth, uvs, tangents, texspace)


def _undeformed_vertices(obj, vertex_count):
    """(the original mesh's vertices, or None, whether they cannot be matched) for an object
    whose modifiers or shape keys may move its evaluated vertices: Blender's undeformed
    coordinates, which Generated coordinates follow, where the stack kept the vertices one
    for one, as deforming modifiers do. Read only for meshes a Generated texture reads."""
    original = getattr(obj, "original", obj)
    data = original.data if original is not None else None
    if data is None or not hasattr(data, "vertices"):
        return None, False
    if not original.modifiers and getattr(data, "shape_keys", None) is None:
        return None, False
    if len(data.vertices) != vertex_count:
        return None, True
    positions = np.empty(vertex_count * 3, dtype=np.float32)
    data.vertices.foreach_get("co", positions)
    return positions.reshape(-1, 3), False


def _mesh_key(obj):
    # Objects sharing one mesh datablock (linked duplicates, collection instances) share
    # their evaluated data only when nothing modified it; the evaluated data pointer says so.
    data = obj.data
    return data.as_pointer() if data is not None else obj.as_pointer()


# Cycles' per-object ray visibility (Object.visible_<kind>); Tandem renders every object as
# seen by every ray, and says so where one turns some off.
OBJECT_VISIBILITY = ("camera", "diffuse", "glossy", "transmission", "shadow")


def export_meshes(depsgraph, materials, warnings, local_mesh=None):
    """World-space triangles of every visible mesh instance. `local_mesh(obj, uv_map,
    tangent_map)` gives an instance's LocalMesh (the viewport's export cache passes its
    own); by default each shared mesh is read once per call (and UV and tangent map)."""
    cache = {}
    if local_mesh is None:

        def local_mesh(obj, uv_map, tangent_map):
            key = (_mesh_key(obj), uv_map, tangent_map)
            if key not in cache:
                cache[key] = _read_local_mesh(obj, uv_map, warnings, tangent_map)
            return cache[key]

    unique = {}  # the evaluated meshes used: one shared by instances counts once
    parts_vertices, parts_indices, parts_material, parts_normals, parts_uvs, parts_offset = [], [], [], [], [], []
    parts_tangents, parts_coords = [], []
    undeformed_of = {}  # mesh key -> _undeformed_vertices, for meshes a Generated texture reads
    vertex_offset = 0
    instances = 0
    faceless = {}  # dicts as ordered sets of object names
    non_finite = {}
    restricted = {}  # objects with some ray visibility off, a holdout or a shadow catcher
    non_finite_instances = 0
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type not in GEOMETRY_TYPES or not inst.show_self:
            continue
        # UVs only for objects whose materials have a texture: a scene without textures carries none.
        if any(not getattr(obj, f"visible_{kind}", True) for kind in OBJECT_VISIBILITY) or any(
            getattr(obj, flag, False) for flag in ("is_holdout", "is_shadow_catcher")
        ):
            restricted[obj.name] = None
        uv_map = materials.uv_map_of(obj, warnings)
        local = local_mesh(obj, uv_map, materials.tangent_map_of(obj, warnings))
        unique[_mesh_key(obj)] = None
        if local.triangles.shape[0] == 0:
            # Point clouds and wire meshes have nothing to hit; named only if nothing else renders.
            faceless[obj.name] = None
            continue
        matrix = np.array(inst.matrix_world, dtype=np.float64)
        # A NaN or infinite transform (or vertex, or a huge scale) makes vertices the native
        # core rejects with the whole render: leave that one instance out, keep the scene.
        world = None
        if np.isfinite(matrix).all():
            with np.errstate(over="ignore", invalid="ignore"):
                world = (local.vertices @ matrix[:3, :3].T + matrix[:3, 3]).astype(np.float32)
        # One pass: the comparison is False for NaN and for infinity alike.
        if world is None or not np.abs(world).max() <= MAX_COORDINATE:
            non_finite[obj.name] = None
            non_finite_instances += 1
            continue
        # A mirroring transform turns the triangles' winding: wound back, each triangle's
        # geometric normal faces where its transformed normals do, as Cycles flips the
        # geometric normals of negatively scaled objects (glass then still knows its inside).
        turn = _corner_order(np.linalg.det(matrix[:3, :3]) < 0.0)
        parts_normals.append(turn(_world_normals(local.corner_normals, matrix[:3, :3])))
        slot_to_material = materials.slots_of(obj)
        slot = np.clip(local.slot_index, 0, len(slot_to_material) - 1)
        parts_vertices.append(world)
        parts_indices.append(turn(local.triangles, per_triangle=True) + np.uint32(vertex_offset))
        parts_material.append(slot_to_material[slot])
        # Smooth faces only, as Cycles: a flat face's round surface is its own plane.
        parts_offset.append(np.where(local.smooth, np.float32(terminator_offset(obj, warnings)), np.float32(0.0)))
        parts_uvs.append(None if local.corner_uvs is None else turn(local.corner_uvs))
        kinds = materials.coordinate_kinds()  # the table grows as objects name their materials
        triangle_kinds = [kinds[m] for m in slot_to_material[slot]]
        undeformed = None
        if "generated" in triangle_kinds:
            key = _mesh_key(obj)
            if key not in undeformed_of:
                undeformed_of[key] = _undeformed_vertices(obj, len(local.vertices))
            undeformed, deformed_topology = undeformed_of[key]
            if deformed_topology:
                note = (
                    f"object '{obj.name}': its modifiers change its vertices, so its Generated coordinates follow "
                    "the modified mesh (Cycles: the undeformed one)"
                )
                if note not in warnings:
                    warnings.append(note)
        parts_coords.append(_corner_coordinates(local, triangle_kinds, turn, undeformed))
        tangents = local.corner_tangents
        parts_tangents.append(
            None if tangents is None else turn(_world_tangent_frames(tangents, local.corner_normals, matrix[:3, :3]))
        )
        vertex_offset += world.shape[0]
        instances += 1
    if non_finite:
        warnings.append(
            f"left out {non_finite_instances} {'object' if non_finite_instances == 1 else 'objects'} with "
            f"{NON_FINITE_REASON}: {name_list(non_finite)}"
        )
    if restricted:
        warnings.append(
            "not modelled, left out: object ray visibility, holdout and shadow catcher (rendered as seen by "
            f"every ray): {name_list(restricted)}"
        )
    left_out = {"faceless": tuple(faceless), "non_finite": tuple(non_finite)}
    if not parts_indices:
        empty = np.zeros((0, 3), dtype=np.float32)
        no_triangles = np.zeros(0, np.float32)
        return MeshExport(
            empty, np.zeros((0, 3), np.uint32), np.zeros(0, np.uint32), empty, no_triangles, 0, 0, **left_out
        )
    corner_uvs = None
    if any(uvs is not None for uvs in parts_uvs):
        corner_uvs = np.concatenate(
            [
                np.zeros((3 * len(i), 2), np.float32) if uvs is None else uvs
                for uvs, i in zip(parts_uvs, parts_indices, strict=True)
            ]
        )
    corner_coords = None
    if any(c is not None for c in parts_coords):
        corner_coords = np.concatenate(
            [
                np.zeros((3 * len(i), 3), np.float32) if c is None else c
                for c, i in zip(parts_coords, parts_indices, strict=True)
            ]
        )
    corner_tangents = None
    if any(t is not None for t in parts_tangents):
        # Meshes without tangents get a zero frame: the normal map is left out on them.
        corner_tangents = np.concatenate(
            [
                np.zeros((3 * len(i), 6), np.float32) if t is None else t
                for t, i in zip(parts_tangents, parts_indices, strict=True)
            ]
        )
    return MeshExport(
        np.concatenate(parts_vertices),
        np.concatenate(parts_indices),
        np.concatenate(parts_material).astype(np.uint32),
        np.concatenate(parts_normals),
        np.concatenate(parts_offset),
        instances,
        len(unique),
        **left_out,
        corner_uvs=corner_uvs,
        corner_tangents=corner_tangents,
        corner_coords=corner_coords,
    )


def _corner_coordinates(local, triangle_kinds, turn, undeformed=None):
    """(3T, 3) corner coordinates of an instance's triangles, each of the kind its
    material's textures read (`triangle_kinds`, None: zeros), or None when none reads any.
    Object coordinates are the mesh's own space, whatever the instance's transform;
    Generated ones follow the `undeformed` vertices where given."""
    wanted = set(triangle_kinds) - {None}
    if not wanted:
        return None
    coords = np.zeros((3 * len(triangle_kinds), 3), np.float32)
    per_corner = np.repeat(np.array(triangle_kinds, dtype=object), 3)
    for kind in wanted:
        rows = per_corner == kind
        coords[rows] = local.corner_coordinates(kind, undeformed)[rows]
    return turn(coords)


def terminator_offset(obj, warnings):
    """Cycles' shadow terminator Geometry Offset of `obj` (0.1 by default), in [0, 1]; its
    Shading Offset, which Tandem does not model, is reported where set."""
    if getattr(obj, "shadow_terminator_shading_offset", 0.0) > 0.0:
        note = f"object '{obj.name}': not modelled, left out: shadow terminator shading offset"
        if note not in warnings:
            warnings.append(note)
    return min(max(float(getattr(obj, "shadow_terminator_geometry_offset", 0.1)), 0.0), 1.0)


def name_list(names, shown=5):
    """'A', 'B', 'C' and 4 more: object names for a report line that stays one line."""
    names = list(names)
    quoted = ", ".join(f"'{name}'" for name in names[:shown])
    return quoted + (f" and {len(names) - shown} more" if len(names) > shown else "")


def _corner_order(mirrored):
    """A function giving per-corner rows (3 per triangle), or with `per_triangle` one row of
    3 corners per triangle, in the order of the triangles wound back (corners 0, 2, 1) when
    `mirrored`; unchanged otherwise."""

    def turn(rows, per_triangle=False):
        if not mirrored:
            return rows
        if per_triangle:
            return rows[:, [0, 2, 1]]
        return rows.reshape(-1, 3, rows.shape[1])[:, [0, 2, 1]].reshape(rows.shape)

    return turn


def _world_tangent_frames(tangents, normals, linear):
    """Per corner the world-space tangent and bitangent of a normal map's frame, from the
    object-space tangents and signs (T, 4) and corner normals (T, 3): the bitangent sign *
    (N x T) made in the object's frame, both turned by the inverse transpose of the linear
    part (as Cycles turns the mixed normal) and divided by the length of the turned normal,
    whose unit vector the world corner normals are (normal_map.h)."""
    try:
        to_world = np.linalg.inv(linear).astype(np.float64)  # rows: v @ inv(M) is (inv(M)^T v)^T
    except np.linalg.LinAlgError:
        to_world = np.eye(3)
    t = tangents[:, :3].astype(np.float64)
    n = normals.astype(np.float64)
    b = np.cross(n, t) * tangents[:, 3:4]
    turned_n = np.linalg.norm(n @ to_world, axis=1, keepdims=True)
    scale = np.where(turned_n > 0.0, 1.0 / np.where(turned_n > 0.0, turned_n, 1.0), 0.0)
    frames = np.concatenate([(t @ to_world) * scale, (b @ to_world) * scale], axis=1)
    return np.where(np.isfinite(frames), frames, 0.0).astype(np.float32)


def _world_normals(normals, linear):
    """Normals to world space: by the inverse transpose of the object's linear part."""
    try:
        to_world = np.linalg.inv(linear)  # rows: n_world = n @ inv(M) is (inv(M)^T n)^T
    except np.linalg.LinAlgError:
        to_world = np.eye(3)  # a degenerate (zero-scale) object: its normals cannot be transformed
    # The normals are normalised below, so the scale of inv(M) is free: making its largest
    # entry 1 keeps a near-singular object's normals finite in float32, which halves the
    # time and memory of this step against float64 (6M corner normals per 2M triangles).
    to_world = (to_world / np.abs(to_world).max()).astype(np.float32)
    world = normals @ to_world
    length = np.sqrt(np.einsum("ij,ij->i", world, world))[:, None]
    world /= np.where(length > 0, length, np.float32(1.0))
    return world
