"""The material table: one entry per Blender material used, plus a default.

Tandem's surface model is the paper's: a Lambertian base, an ideal mirror and ideal
glass, mixed by the Principled BSDF's Metallic and Transmission weights, plus emission.
Inputs outside that model are reported once per material."""

from dataclasses import dataclass

import numpy as np

# Blender's default surface colour for objects without a material.
DEFAULT_BASE_COLOR = (0.8, 0.8, 0.8)
# Blender's default IOR of the Principled BSDF.
DEFAULT_IOR = 1.45


@dataclass(frozen=True)
class SurfaceModel:
    base_color: tuple = DEFAULT_BASE_COLOR
    metallic: float = 0.0
    transmission: float = 0.0
    ior: float = DEFAULT_IOR
    emission: tuple = (0.0, 0.0, 0.0)  # radiance: Emission Color * Emission Strength


def _principled_node(material):
    tree = material.node_tree
    if tree is None:
        return None
    output = next(
        (n for n in tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output),
        None,
    ) or next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"), None)
    if output is None or not output.inputs["Surface"].is_linked:
        return None
    node = output.inputs["Surface"].links[0].from_node
    return node if node.type == "BSDF_PRINCIPLED" else None


# Principled BSDF inputs Tandem does not model, with the value at which leaving them out
# changes nothing: a material that sets one otherwise gets a warning.
UNMODELLED_INPUTS = (
    ("Specular IOR Level", 0.0, "specular layer"),
    ("Coat Weight", 0.0, "coat"),
    ("Sheen Weight", 0.0, "sheen"),
    ("Subsurface Weight", 0.0, "subsurface"),
    ("Alpha", 1.0, "alpha"),
)
# Inputs that must be unlinked because Tandem reads their value, not a texture.
VALUE_INPUTS = ("Base Color", "Metallic", "Transmission Weight", "IOR", "Emission Color", "Emission Strength")


def _differs(socket, neutral):
    return socket is not None and (socket.is_linked or abs(float(socket.default_value) - neutral) > 1e-6)


def surface_of(material, warnings):
    """Tandem's surface model of a Blender material (None: the default grey)."""
    if material is None:
        return SurfaceModel()
    node = _principled_node(material)
    if node is None:
        if material.node_tree is not None and any(n.type == "OUTPUT_MATERIAL" for n in material.node_tree.nodes):
            warnings.append(
                f"material '{material.name}': only the Principled BSDF is supported so far, using its viewport colour"
            )
        return SurfaceModel(base_color=tuple(material.diffuse_color[:3]))
    notes = [label for name, neutral, label in UNMODELLED_INPUTS if _differs(node.inputs.get(name), neutral)]
    linked = [name for name in VALUE_INPUTS if node.inputs[name].is_linked]
    values = {name: node.inputs[name].default_value for name in VALUE_INPUTS}
    metallic = min(max(float(values["Metallic"]), 0.0), 1.0)
    transmission = min(max(float(values["Transmission Weight"]), 0.0), 1.0)
    if (metallic > 0.0 or transmission > 0.0) and _differs(node.inputs.get("Roughness"), 0.0):
        notes.append("roughness (metal and glass are rendered as ideal mirror and glass)")
    if notes:
        warnings.append(f"material '{material.name}': not modelled, left out: {', '.join(notes)}")
    if linked:
        warnings.append(
            f"material '{material.name}': textures are not supported yet, using the unlinked values of "
            f"{', '.join(linked)}"
        )
    strength = max(float(values["Emission Strength"]), 0.0)
    return SurfaceModel(
        base_color=tuple(values["Base Color"][:3]),
        metallic=metallic,
        transmission=transmission,
        ior=min(max(float(values["IOR"]), 1.0), 1000.0),
        emission=tuple(c * strength for c in values["Emission Color"][:3]),
    )


class MaterialTable:
    """Maps Blender materials to indices of the native material arrays (0 = default)."""

    def __init__(self, warnings):
        self._warnings = warnings
        self._index = {}
        self.surfaces = [SurfaceModel()]
        self.names = ["<default>"]

    def index_of(self, material):
        if material is None:
            return 0
        key = material.as_pointer()
        if key not in self._index:
            self._index[key] = len(self.surfaces)
            self.surfaces.append(surface_of(material, self._warnings))
            self.names.append(material.name)
        return self._index[key]

    def slots_of(self, obj):
        """Material index per material slot of `obj` (at least one entry)."""
        slots = [self.index_of(slot.material) for slot in obj.material_slots]
        return np.array(slots or [0], dtype=np.uint32)

    def arrays(self):
        """The RenderJob keyword arguments of the table."""

        def column(name, width=None):
            values = np.array([getattr(s, name) for s in self.surfaces], dtype=np.float32)
            return values.reshape(-1, width) if width else values

        return {
            "base_colors": column("base_color", 3),
            "metallic": column("metallic"),
            "transmission": column("transmission"),
            "ior": column("ior"),
            "emission": column("emission", 3),
        }
