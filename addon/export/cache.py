"""The viewport's export, kept between updates and redone only where the scene changed.

One cache per kind of data: the triangles of each evaluated mesh in its own space (shared
by its instances, read again only when its geometry changed), the world-space assembly of
all instances (redone from the cached meshes when an object moved, appeared or
disappeared: the transform is applied here), the material table (a material edit
re-reads that material only), the lights and the world colour. Counters say what was
re-exported, so tests (and the status line) can tell a transform-only change from a
geometry change.
"""

from dataclasses import dataclass, field

import numpy as np

from . import _nothing_to_render
from .changes import KINDS
from .errors import ExportError
from .lights import LightsExport, export_lights
from .materials import MaterialTable, surface_of
from .mesh import GEOMETRY_TYPES, _mesh_key, _read_local_mesh, export_meshes
from .world import export_world_color


class CachedMaterialTable(MaterialTable):
    """The material table, keyed by the original material (stable across evaluations and
    renames), that re-reads one material in place: its index, and so every triangle's
    material, stays."""

    def __init__(self):
        super().__init__([])
        self._notes = {}  # key -> the warnings of that material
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
        self.surfaces[index] = surface_of(material, notes)
        self.names[index] = material.name
        self._notes[key] = notes
        self.reads += 1

    def refresh(self, material):
        """Reads `material` again if the table has it; returns whether it did."""
        key = self.key_of(material)
        index = self._index.get(key)
        if index is None:
            return False
        self._read(index, key, material)
        return True

    @property
    def warnings(self):
        return [note for notes in self._notes.values() for note in notes]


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
        rows.append((obj.name_full, persistent, matrix, _mesh_key(obj)))
    return tuple(rows)


class ExportCache:
    """The current export of one viewport, and what it took to get there."""

    def __init__(self):
        self.counters = Counters()
        self.reset()

    def reset(self):
        """Forget everything: the next update exports the whole scene (counters stay)."""
        self._meshes = {}  # mesh key -> LocalMesh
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
        if "assembly" in kinds or ("scene" in kinds and instance_signature(depsgraph) != self._assembly.signature):
            self._assemble(depsgraph, None if full else changes.geometry, None if full else changes.geometry_data)
            refresh.geometry = True
        if "materials" in kinds and not full:
            names = None if changes.all_materials else changes.materials
            refresh.shading |= self._refresh_materials(depsgraph, names)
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
        again only if it is new, its object is new or its geometry changed."""
        previous = self._assembly.objects
        used = {}

        def local_mesh(obj):
            key = _mesh_key(obj)
            local = used.get(key)
            if local is not None:
                return local
            local = self._meshes.get(key)
            if local is None or _is_dirty(obj, previous, dirty_objects, dirty_data):
                local = _read_local_mesh(obj)
                self.counters.mesh_reads += 1
            used[key] = local
            return local

        warnings = []
        reads_before = self.materials.reads
        mesh = export_meshes(depsgraph, self.materials, warnings, local_mesh)
        self.counters.material_reads += self.materials.reads - reads_before
        self.counters.assemblies += 1
        self._meshes = used  # meshes no instance uses any more are dropped
        if mesh.triangle_count == 0:
            raise ExportError(_nothing_to_render(mesh))
        self.mesh = mesh
        signature = instance_signature(depsgraph)
        self._assembly = _Assembly(signature, frozenset(row[0] for row in signature), warnings)

    def _refresh_materials(self, depsgraph, names):
        """Reads the changed materials (all when `names` is None) that the table has."""
        changed = False
        for block in depsgraph.ids:
            if block.id_type != "MATERIAL":
                continue
            if names is not None and block.name_full not in names:
                continue
            if self.materials.refresh(block):
                self.counters.material_reads += 1
                changed = True
        return changed

    def job_inputs(self):
        """The RenderJob keyword arguments besides the scene, camera, size and settings."""
        return {
            **self.materials.arrays(),
            "triangle_material": self.mesh.triangle_material,
            "corner_normals": self.mesh.corner_normals,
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
