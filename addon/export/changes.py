"""What a batch of depsgraph updates changed, as the re-exports the viewport needs.

Blender reports each changed data-block once per batch (``depsgraph.updates`` in
``view_update``, or in a ``depsgraph_update_post`` handler) with three flags: transform,
geometry and shading. Measured on Blender 5.0, an edit sends:

- moving an object: its Object, transform only;
- editing its mesh or adding a modifier: its Object and its Mesh, geometry (and shading);
- a material input: the Material, its node tree, and every Object and Mesh using it with
  shading only;
- a light's power or colour: its Object (geometry, shading) and the Light data-block
  (Blender 5.1, where every light has a node tree: that node tree too);
- the world's background: the World and its node tree;
- an image's pixels (painting, or ``update_tag()``): the Image, and the materials, node
  trees, objects and meshes using it, shading only;
- a render setting, hiding an object (eye icon) or adding, removing, linking objects: the
  Scene, often with the Collection and shading-only updates of every object.

So shading-only updates of mesh objects are not geometry changes (a material edit sends
them), and a Scene or Collection update means: compare the settings and the set of
visible instances, re-export what differs.
"""

from dataclasses import dataclass, field

from .mesh import GEOMETRY_TYPES

# Data-blocks whose geometry an object evaluates to a mesh from.
GEOMETRY_DATA = frozenset({"MESH", "CURVE", "CURVES", "METABALL", "LATTICE", "POINTCLOUD", "VOLUME"})
# What can be re-exported, in the order ExportCache.update does it.
KINDS = ("meshes", "assembly", "images", "materials", "lights", "world", "scene")


@dataclass
class Changes:
    """The re-exports one batch of updates needs. Names are ``name_full`` of the data-blocks."""

    full: bool = False  # export everything: the first update, or after a failed one
    geometry: set = field(default_factory=set)  # objects whose evaluated mesh changed
    geometry_data: set = field(default_factory=set)  # mesh (curve, ...) data-blocks that changed
    transforms: set = field(default_factory=set)  # objects (meshes, empties, instancers) that moved
    materials: set = field(default_factory=set)
    all_materials: bool = False  # a node tree changed without its material in the batch
    images: set = field(default_factory=set)  # images that changed (painted, reloaded)
    lights: bool = False
    world: bool = False
    scene: bool = False  # settings, visibility, objects added or removed: compare and see

    def reexports(self):
        """The set of KINDS to redo: 'meshes' (read those meshes again), 'assembly' (the
        world-space triangle arrays from the cached meshes: a new native scene), 'images'
        (the textures reading them), 'materials', 'lights', 'world', 'scene' (compare
        settings, lights, world and the instance list). Empty: nothing to do."""
        if self.full:
            return set(KINDS)
        kinds = set()
        if self.geometry or self.geometry_data:
            kinds |= {"meshes", "assembly"}
        if self.transforms:
            kinds.add("assembly")
        if self.materials or self.all_materials:
            kinds.add("materials")
        if self.images:
            kinds.add("images")
        if self.lights:
            kinds.add("lights")
        if self.world:
            kinds.add("world")
        if self.scene:
            kinds.add("scene")
        return kinds

    def merge(self, other):
        """Both batches' changes (view_update may run several times before a draw)."""
        self.full |= other.full
        self.geometry |= other.geometry
        self.geometry_data |= other.geometry_data
        self.transforms |= other.transforms
        self.materials |= other.materials
        self.all_materials |= other.all_materials
        self.images |= other.images
        self.lights |= other.lights
        self.world |= other.world
        self.scene |= other.scene
        return self


def _name(id_block):
    return getattr(id_block, "name_full", id_block.name)


def classify_updates(updates):
    """Changes of a sequence of depsgraph updates (DepsgraphUpdate or anything with `id`,
    `is_updated_transform`, `is_updated_geometry`, `is_updated_shading`)."""
    changes = Changes()
    node_trees = False
    for update in updates:
        block = update.id
        kind = block.id_type
        transform, geometry = update.is_updated_transform, update.is_updated_geometry
        shading = update.is_updated_shading
        if kind == "OBJECT":
            object_type = block.type
            if object_type == "LIGHT":
                # Any flag: its transform, its data (power, size: 'geometry') or its visibility.
                changes.lights |= transform or geometry or shading
            elif object_type == "CAMERA":
                pass  # the viewport's view comes from the 3D view, read when it draws
            elif object_type in GEOMETRY_TYPES:
                if geometry:
                    changes.geometry.add(_name(block))
                if transform:
                    changes.transforms.add(_name(block))
                if not (transform or geometry or shading):
                    # An object setting without a flag of its own (its shadow terminator
                    # offset, say): compared through the instances' signature.
                    changes.scene = True
            elif transform or geometry:
                # Empties and other parents: instancers move their instances, which get
                # no update of their own.
                changes.transforms.add(_name(block))
        elif kind in GEOMETRY_DATA:
            if geometry:
                changes.geometry_data.add(_name(block))
        elif kind == "MATERIAL":
            changes.materials.add(_name(block))
        elif kind == "LIGHT":
            changes.lights = True
        elif kind == "IMAGE":
            changes.images.add(_name(block))
        elif kind == "WORLD":
            changes.world = True
        elif kind in ("SCENE", "COLLECTION"):
            changes.scene = True
        elif kind == "NODETREE":
            node_trees = True
    if node_trees and not changes.materials and not changes.world and not changes.lights:
        # A node group edited on its own: every material and the world may use it. (With
        # a light in the batch, the node tree is that light's own, as Blender 5.1 sends.)
        changes.all_materials = True
        changes.world = True
    return changes
