"""The viewport's export, kept between updates and redone only where the scene changed.

One cache per kind of data: the triangles of each evaluated mesh in its own space (shared
by its instances, read again only when its geometry changed), the world-space assembly of
all instances (redone from the cached meshes when an object moved, appeared or
disappeared: the transform is applied here), the material table (a material edit
re-reads that material only), the lights and the world colour. Counters say what was
re-exported, so tests (and the status line) can tell a transform-only change from a
geometry change. Textured materials need UVs: a mesh is cached per UV map it is read
with, and a material edit that changes which map its texture reads (or adds or removes
the texture) reassembles, reading only the meshes that now need other UVs.
"""

from dataclasses import dataclass, field

import numpy as np

from . import _nothing_to_render
from .changes import KINDS
from .colour_nodes import image_chain, incoming
from .errors import ExportError
from .lights import LightsExport, export_lights
from .materials import TEXTURED_FACTORS, MaterialTable, _surface_node, surface_of
from .mesh import GEOMETRY_TYPES, _mesh_key, _read_local_mesh, export_meshes
from .world import export_world_color


class CachedMaterialTable(MaterialTable):
    """The material table, keyed by the original material (stable across evaluations and
    renames), that re-reads one material in place: its index, and so every triangle's
    material, stays."""

    def __init__(self):
        super().__init__([])
        self._notes = {}  # key -> the warnings of that material
        self._images = {}  # key -> the names of the images its textures read
        self.reads = 0  # materials read, in total

    @staticmethod
    def key_of(material):
        return material.original.as_pointer()

    def index_of(self, material):
        if material is None:
            return 0
        key = self.key_of(material)
        index = self._index.get(key)
        if index is None:
            index = self._index[key] = len(self.surfaces)
            self.surfaces.append(None)
            self.names.append(None)
            self._read(index, key, material)
        return index

    def _read(self, index, key, material):
        notes = []
        self.surfaces[index] = surface_of(material, notes, self.textures)
        self.names[index] = material.name
        self._notes[key] = notes
        self._images[key] = _texture_images(material)
        self.reads += 1

    def refresh(self, material):
        """Reads `material` again if the table has it. Returns None if it has not, else
        whether the UV map its textures read, its normal map's tangents, or the corner
        coordinates its textures read changed."""
        key = self.key_of(material)
        index = self._index.get(key)
        if index is None:
            return None
        before = self.surfaces[index]
        self._read(index, key, material)
        after = self.surfaces[index]
        return (after.uv_map, after.tangent_map, after.coordinates) != (
            before.uv_map,
            before.tangent_map,
            before.coordinates,
        )

    def uses_images(self, names):
        """Whether a material of the table reads one of the images `names`."""
        return any(image in names for images in self._images.values() for image in images)

    @property
    def warnings(self):
        return [note for notes in self._notes.values() for note in notes]


def _texture_images(material):
    """The names of the images Image Textures feed `material` with (through the colour and
    math nodes Tandem reads): on the Base Color, the textured factors, the Emission Color,
    the normal map (through a Normal Map node's Color), a Bump's Height, or an Emission
    shader's Color."""
    node = _surface_node(material)
    if node is None or node.type not in ("BSDF_PRINCIPLED", "EMISSION"):
        return set()
    if node.type == "EMISSION":
        sockets = [node.inputs["Color"], node.inputs["Strength"]]
    else:
        sockets = [node.inputs.get(name) for name in ("Base Color", *TEXTURED_FACTORS, "Emission Color")]
        normal = node.inputs.get("Normal")
        source = incoming(normal) if normal is not None else None
        if source is not None and source.from_node.type == "BUMP":
            if not source.from_node.mute:
                sockets.append(source.from_node.inputs["Height"])
            source = incoming(source.from_node.inputs["Normal"])
        if source is not None and source.from_node.type == "NORMAL_MAP":
            sockets.append(source.from_node.inputs["Color"])
    names = set()
    for socket in sockets:
        link = incoming(socket) if socket is not None else None
        if link is None:
            continue
        link, ops = image_chain(link)
        source = link.from_node
        image = getattr(source, "image", None) if ops is not None else None
        if image is not None:
            names.add(image.name_full)
    return names


@dataclass
class Counters:
    """What the cache re-exported since it was made (or reset)."""

    mesh_reads: int = 0  # evaluated meshes read with foreach_get
    assemblies: int = 0  # world-space triangle arrays built from the cached meshes
    material_reads: int = 0  # single materials read
    light_exports: int = 0
    world_exports: int = 0


@dataclass
class Refresh:
    """What one update changed in what the render takes."""

    geometry: bool = False  # the triangles: a new native scene (and trees) is needed
    shading: bool = False  # materials, lights or world: a new job on the same scene


@dataclass
class _Assembly:
    signature: tuple = ()
    objects: frozenset = frozenset()  # names of the objects assembled
    warnings: list = field(default_factory=list)


def instance_signature(depsgraph):
    """Which mesh instances are visible, and where: what an assembly depends on besides the
    meshes themselves. Cheap next to an assembly (one matrix per instance, no triangles)."""
    rows = []
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type not in GEOMETRY_TYPES or not inst.show_self:
            continue
        matrix = np.array(inst.matrix_world, dtype=np.float64).tobytes()
        persistent = tuple(inst.persistent_id) if inst.is_instance else ()
        # The shadow terminator offsets go into the assembly (with each triangle, or as a warning).
        offsets = tuple(getattr(obj, f"shadow_terminator_{kind}_offset", 0.0) for kind in ("geometry", "shading"))
        rows.append((obj.name_full, persistent, matrix, _mesh_key(obj), offsets))
    return tuple(rows)


class ExportCache:
    """The current export of one viewport, and what it took to get there."""

    def __init__(self):
        self.counters = Counters()
        self.reset()

    def reset(self):
        """Forget everything: the next update exports the whole scene (counters stay)."""
        self._meshes = {}  # (mesh key, UV map) -> LocalMesh
        self._mesh_notes = {}  # (mesh key, UV map) -> the warnings of reading it
        self._assembly = _Assembly()
        self.materials = CachedMaterialTable()
        self.mesh = None  # MeshExport of the last assembly
        self.lights = LightsExport()
        self._light_warnings = []
        self.world_color = np.zeros(3, np.float32)

    @property
    def ready(self):
        return self.mesh is not None

    @property
    def warnings(self):
        return self._assembly.warnings + self.materials.warnings + self._light_warnings

    def update(self, depsgraph, changes):
        """Re-exports what `changes` (a Changes) needs; returns a Refresh. On an error the
        cache is reset, so the next update starts over."""
        try:
            return self._update(depsgraph, changes)
        except BaseException:
            self.reset()
            raise

    def _update(self, depsgraph, changes):
        if changes.full:
            self.reset()
        full = not self.ready
        kinds = set(KINDS) if full else changes.reexports()
        refresh = Refresh()
        assemble = "assembly" in kinds
        if "images" in kinds and not full and self.materials.uses_images(changes.images):
            # An image a texture reads changed (painted, reloaded): read the materials and
            # their images again; the assembly maps the triangles to the new table.
            self.materials = CachedMaterialTable()
            assemble = True
        elif "materials" in kinds and not full:
            changed, uv_changed = self._refresh_materials(
                depsgraph, None if changes.all_materials else changes.materials
            )
            refresh.shading |= changed
            # A texture added, removed or reading another UV map: those objects need other UVs.
            assemble |= uv_changed
        if not assemble and "scene" in kinds:
            assemble = instance_signature(depsgraph) != self._assembly.signature
        if assemble:
            moved = self._assemble(
                depsgraph, None if full else changes.geometry, None if full else changes.geometry_data
            )
            refresh.geometry |= moved
            refresh.shading = True  # triangle materials, normals or UVs may differ
        if "lights" in kinds or "scene" in kinds:
            # Hiding a light sends only a Scene update: export the lights (cheap) and compare.
            warnings = []
            lights = export_lights(depsgraph, warnings)
            self.counters.light_exports += 1
            if "lights" in kinds or not _same_arrays(lights.arrays(), self.lights.arrays()):
                self.lights = lights
                self._light_warnings = warnings
                refresh.shading = True
        if "world" in kinds or "scene" in kinds:
            color = export_world_color(depsgraph.scene)
            self.counters.world_exports += 1
            if full or not np.array_equal(color, self.world_color):
                self.world_color = color
                refresh.shading = True
        return refresh

    def _assemble(self, depsgraph, dirty_objects, dirty_data):
        """World-space triangles of every instance from the cached meshes; a mesh is read
        again only if it is new, its object is new, its geometry changed or it needs other
        UVs. Returns whether the triangles differ from the last assembly's (else the native
        scene and its trees can stay)."""
        previous = self._assembly.objects
        used = {}
        notes = {}

        def local_mesh(obj, uv_map, tangent_map):
            key = (_mesh_key(obj), uv_map, tangent_map)
            local = used.get(key)
            if local is not None:
                return local
            local = self._meshes.get(key)
            if local is None or _is_dirty(obj, previous, dirty_objects, dirty_data):
                read_notes = []
                local = _read_local_mesh(obj, uv_map, read_notes, tangent_map)
                self._mesh_notes[key] = read_notes
                self.counters.mesh_reads += 1
            used[key] = local
            notes[key] = self._mesh_notes.get(key, [])
            return local

        warnings = []
        reads_before = self.materials.reads
        mesh = export_meshes(depsgraph, self.materials, warnings, local_mesh)
        self.counters.material_reads += self.materials.reads - reads_before
        self.counters.assemblies += 1
        self._meshes = used  # meshes no instance uses any more are dropped
        self._mesh_notes = notes
        if mesh.triangle_count == 0:
            raise ExportError(_nothing_to_render(mesh))
        old, self.mesh = self.mesh, mesh
        signature = instance_signature(depsgraph)
        read_warnings = [note for key_notes in notes.values() for note in key_notes]
        self._assembly = _Assembly(signature, frozenset(row[0] for row in signature), warnings + read_warnings)
        same = (
            old is not None
            and np.array_equal(old.indices, mesh.indices)
            and np.array_equal(old.vertices, mesh.vertices)
        )
        return not same

    def _refresh_materials(self, depsgraph, names):
        """Reads the changed materials (all when `names` is None) that the table has.
        Returns (whether one was read, whether the UV or tangent map of one changed)."""
        changed = uv_changed = False
        for block in depsgraph.ids:
            if block.id_type != "MATERIAL":
                continue
            if names is not None and block.name_full not in names:
                continue
            refreshed = self.materials.refresh(block)
            if refreshed is not None:
                self.counters.material_reads += 1
                changed = True
                uv_changed |= refreshed
        return changed, uv_changed

    def job_inputs(self):
        """The RenderJob keyword arguments besides the scene, camera, size and settings."""
        return {
            **self.materials.arrays(),
            "triangle_material": self.mesh.triangle_material,
            "corner_normals": self.mesh.corner_normals,
            "terminator_offset": self.mesh.terminator_offset,
            "corner_uvs": self.mesh.corner_uvs,
            "corner_tangents": self.mesh.corner_tangents,
            "corner_coords": self.mesh.corner_coords,
            "lights": self.lights.arrays(),
            "world_color": self.world_color,
        }


def _same_arrays(a, b):
    """Whether two dicts of arrays (or lists) hold the same values."""
    if a.keys() != b.keys():
        return False
    return all(np.array_equal(np.asarray(a[key]), np.asarray(b[key])) for key in a)


def _is_dirty(obj, previous_objects, dirty_objects, dirty_data):
    if dirty_objects is None:
        return True  # a full export reads everything
    name = obj.name_full
    if name in dirty_objects or name not in previous_objects:
        return True
    data = obj.original.data
    return data is not None and data.name_full in dirty_data
