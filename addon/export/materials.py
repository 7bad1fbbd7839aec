"""The material table: one entry per Blender material used, plus a default.

Tandem's surface model is the Principled BSDF without its coat, sheen and subsurface: a
Lambertian base under the dielectric specular layer (Specular IOR Level and Tint), metal
and glass mixed by the Metallic and Transmission weights (ideal mirror and glass at
Roughness 0, GGX lobes above it: single-scatter as Cycles' "GGX" distribution, and with
"Multiscatter GGX" they get back the energy of light that bounces between their
microfacets, as in Cycles), plus emission, all scaled by Alpha, whose rest passes straight
through (Cycles' transparency, shadows included). An Image Texture on the Base
Color is sampled through a UV map (bilinear, Blender's texel centres and extension
modes); one on Roughness, Metallic, Transmission or Alpha gives that factor at each point (its grey
value or its colour's luminance, or the image's alpha from the node's Alpha output); a
tangent-space Normal Map node reading an Image Texture on the Normal input bends the
shading normal in the frame of the UV map's tangents. An Emission shader is emission
alone. Emissive surfaces are sampled as lights unless the material's Emission Sampling is
None. Inputs outside that model are reported
once per material."""

from dataclasses import dataclass

import numpy as np

from .colour_nodes import incoming
from .textures import TextureTable

# Blender's default surface colour for objects without a material.
DEFAULT_BASE_COLOR = (0.8, 0.8, 0.8)
# Blender's default IOR of the Principled BSDF.
DEFAULT_IOR = 1.45
# Roughness at or below which metal and glass are ideal mirror and glass: GGX alpha^2 of
# 2e-10 (Cycles' BSDF_ROUGHNESS_SQ_THRESH, which Tandem's core uses too).
SMOOTH_ROUGHNESS = 2e-10**0.25


@dataclass(frozen=True)
class SurfaceModel:
    base_color: tuple = DEFAULT_BASE_COLOR
    metallic: float = 0.0
    transmission: float = 0.0
    ior: float = DEFAULT_IOR
    roughness: float = 0.0  # of metal, glass and the specular layer (GGX alpha = roughness^2)
    alpha: float = 1.0  # opacity; 1 - alpha passes through
    multiscatter: bool = False  # Multiscatter GGX: the rough lobes' energy compensation
    # The specular layer over the base: Cycles' Specular IOR Level (0: none, as for objects
    # without a material, whose surface Cycles makes a plain Diffuse BSDF) and Tint.
    specular_ior_level: float = 0.0
    specular_tint: tuple = (1.0, 1.0, 1.0)
    emission: tuple = (0.0, 0.0, 0.0)  # radiance: Emission Color * Emission Strength
    emission_sampled: bool = True  # its triangles are sampled as lights (Cycles' Emission Sampling)
    # Cycles' Bump Map Correction: the specular lobes' normal turned where it reflects too low.
    bump_map_correction: bool = True
    base_color_texture: int = -1  # index into the texture table, or -1
    # Textures on the factor inputs and the Emission Color (indices into the texture
    # table, or -1); a textured emission is the strength times the texture.
    roughness_texture: int = -1
    metallic_texture: int = -1
    transmission_texture: int = -1
    alpha_texture: int = -1
    ior_texture: int = -1
    specular_ior_level_texture: int = -1
    emission_strength_texture: int = -1  # multiplies the emission
    emission_texture: int = -1
    uv_map: str | None = None  # the UV map the textures read ("" = the active render map); None: no texture
    # The corner coordinates textures read ("generated" or "object"; None: none do).
    coordinates: str | None = None
    # A tangent-space Normal Map node on the Normal input: its image, Strength, and the UV
    # map whose tangents frame it ("" = the active render map; None: no normal map).
    normal_map_texture: int = -1
    normal_map_strength: float = 1.0
    tangent_map: str | None = None
    # A Bump node on the Normal input (over the normal map where its Normal is one): the
    # image its Height reads, Strength, and Distance (negative when inverted).
    bump_texture: int = -1
    bump_strength: float = 1.0
    bump_distance: float = 0.0


def _surface_node(material):
    """The shader node linked to the material's active output's Surface, or None."""
    tree = material.node_tree
    if tree is None:
        return None
    output = next(
        (n for n in tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output),
        None,
    ) or next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"), None)
    if output is None or not output.inputs["Surface"].is_linked:
        return None
    return output.inputs["Surface"].links[0].from_node


def _emission_sampled(material):
    """Cycles' per-material Emission Sampling: anything but None samples the emitter as a
    light (Front, Back and Auto too: Tandem's emitters are sampled on both sides)."""
    # From the original: the evaluated copy keeps a setting changed since the last
    # depsgraph update (changing it tags nothing for re-evaluation).
    cycles = getattr(getattr(material, "original", material), "cycles", None)
    return getattr(cycles, "emission_sampling", "AUTO") != "NONE"


def _bump_map_correction(material):
    """Cycles' per-material Bump Map Correction (on by default), read like Emission Sampling."""
    cycles = getattr(getattr(material, "original", material), "cycles", None)
    return bool(getattr(cycles, "use_bump_map_correction", True))


def _emitted(material, colour, strength, warnings):
    """The radiance Color * Strength, with negative parts (which Tandem does not model) at 0."""
    colour, strength = [float(c) for c in colour[:3]], float(strength)
    if strength < 0.0 or min(colour) < 0.0:
        warnings.append(f"material '{material.name}': negative emission is not modelled, clamped to 0")
    return tuple(max(c, 0.0) * max(strength, 0.0) for c in colour)


def _emission_surface(material, node, warnings, textures):
    """An Emission shader: light of Color (a value, or a texture) * Strength (a value, or a
    texture), nothing reflected."""
    owner = f"material '{material.name}'"
    read = {}  # input name -> (texture index, TextureReads)
    for name in ("Color", "Strength"):
        link = incoming(node.inputs[name])
        if link is None:
            continue
        found = textures.image_texture(material, name, link, warnings) if textures is not None else None
        if found is not None:
            read[name] = found
        elif textures is None:
            warnings.append(f"{owner}: the Emission {name} is linked; using its unlinked value")
    reads = [found[1] for found in read.values()]
    return SurfaceModel(
        base_color=(0.0, 0.0, 0.0),
        emission=_emitted(
            material,
            (1.0, 1.0, 1.0) if "Color" in read else node.inputs["Color"].default_value,
            1.0 if "Strength" in read else node.inputs["Strength"].default_value,
            warnings,
        ),
        emission_sampled=_emission_sampled(material),
        emission_texture=read["Color"][0] if "Color" in read else -1,
        emission_strength_texture=read["Strength"][0] if "Strength" in read else -1,
        uv_map=_one_map([r.uv_map for r in reads if r.uv_map is not None], owner, "its textures read", warnings),
        coordinates=_one_kind([r.coordinates for r in reads if r.coordinates is not None], owner, warnings),
    )


# Principled BSDF inputs Tandem does not model, with the value at which leaving them out
# changes nothing (None: only a link does): a material that sets one otherwise, or links
# it, gets a warning.
UNMODELLED_INPUTS = (
    ("Anisotropic", 0.0, "anisotropy"),
    ("Diffuse Roughness", 0.0, "diffuse roughness"),
    ("Coat Weight", 0.0, "coat"),
    ("Sheen Weight", 0.0, "sheen"),
    ("Subsurface Weight", 0.0, "subsurface"),
    ("Thin Film Thickness", 0.0, "thin film"),
)
# Inputs an Image Texture may drive: the base colour, and factors by their RenderJob key
# in factor_textures.
TEXTURED_FACTORS = {
    "Roughness": "roughness",
    "Metallic": "metallic",
    "Transmission Weight": "transmission",
    "Alpha": "alpha",
    "IOR": "ior",
    "Specular IOR Level": "specular_ior_level",
    "Emission Strength": "emission_strength",
}
# Inputs that must be unlinked because Tandem reads their value, not a texture (except the
# Base Color and TEXTURED_FACTORS, which may come from an Image Texture).
VALUE_INPUTS = (
    "Base Color",
    "Metallic",
    "Roughness",
    "Transmission Weight",
    "IOR",
    "Specular IOR Level",
    "Specular Tint",
    "Alpha",
    "Emission Color",
    "Emission Strength",
)


def _normal_map(material, socket, textures, notes, warnings):
    """(texture index, Strength, tangent UV map, the image's TextureReads) of a tangent-space Normal Map
    node reading an Image Texture on the Normal input `socket`, or None for any other link
    (named in `notes`, what the material leaves out) or an unusable image (a warning)."""
    owner = f"material '{material.name}'"
    node = incoming(socket).from_node
    if node.type == "NORMAL_MAP" and node.mute:  # passes no normal on: the surface's own
        return None
    if node.type != "NORMAL_MAP" or node.space != "TANGENT":
        what = f"a '{node.name}' node" if node.type != "NORMAL_MAP" else f"a Normal Map in {node.space.lower()} space"
        notes.append(f"normal input from {what}")
        return None
    color = node.inputs["Color"]
    if incoming(color) is None:
        notes.append("a Normal Map without an image on its Color")
        return None
    found = textures.image_texture(material, "Normal Map Color", incoming(color), warnings)
    if found is None:
        return None
    strength = node.inputs["Strength"]
    if strength.is_linked:
        warnings.append(f"{owner}: the Normal Map's Strength is linked; using its unlinked value")
    return found[0], min(max(float(strength.default_value), 0.0), 10.0), node.uv_map, found[1]


def _bump(material, node, textures, warnings):
    """(texture index, Strength, Distance (negative when inverted), TextureReads) of a Bump
    node whose Height reads an Image Texture, or None: an unlinked Height (no slope, no
    bump) or one Tandem cannot read (a warning). Its Filter Width only sets how far apart
    Cycles takes its finite differences; Tandem takes their limit, the UV derivative."""
    owner = f"material '{material.name}'"
    height = incoming(node.inputs["Height"])
    if height is None:
        return None
    found = textures.image_texture(material, "Bump Height", height, warnings)
    if found is None:
        return None
    if textures.entries[found[0]].get("interpolation") == "closest":
        warnings.append(
            f"{owner}: the Bump's Height comes from a Closest image, whose heights are flat within each texel "
            "(Tandem takes their slope at the point: none; Cycles a tenth of a pixel's steps)"
        )
    for name in ("Strength", "Distance"):
        if incoming(node.inputs[name]) is not None:
            warnings.append(f"{owner}: the Bump's {name} is linked; using its unlinked value")
    distance = float(node.inputs["Distance"].default_value)
    # Cycles takes max(Strength, 0): above 1 the tilt is extrapolated.
    strength = max(float(node.inputs["Strength"].default_value), 0.0)
    return found[0], strength, -distance if node.invert else distance, found[1]


def _normal_input(material, socket, textures, notes, warnings):
    """(normal map, bump) on the Normal input `socket`: _normal_map's and _bump's results
    (each None where absent), a Bump's own Normal input read as the Normal input is."""
    link = incoming(socket)
    if link is None:
        return None, None
    if link.from_node.type != "BUMP":
        return _normal_map(material, socket, textures, notes, warnings), None
    bump_node = link.from_node
    if bump_node.mute:  # passes its Normal on
        under = bump_node.inputs["Normal"]
        return (_normal_map(material, under, textures, notes, warnings) if incoming(under) else None), None
    bump = _bump(material, bump_node, textures, warnings)
    under = bump_node.inputs["Normal"]
    normal_map = _normal_map(material, under, textures, notes, warnings) if incoming(under) is not None else None
    return normal_map, bump


def _one_map(maps, owner, readers, warnings):
    """The first of the UV maps `maps` ("" = the active render map), or None when empty;
    a warning when they differ, as Tandem reads one map per material and object."""
    maps = list(dict.fromkeys(maps))
    if len(maps) > 1:
        warnings.append(f"{owner}: {readers} different UV maps; all use '{maps[0] or 'the active render map'}'")
    return maps[0] if maps else None


def _one_kind(kinds, owner, warnings):
    """The first of the corner coordinate kinds `kinds`, or None when empty; a warning when
    they differ, as Tandem gives a triangle one kind of corner coordinates."""
    kinds = list(dict.fromkeys(kinds))
    if len(kinds) > 1:
        names = " and ".join(k.title() for k in kinds)
        warnings.append(f"{owner}: its textures read {names} coordinates; all read {kinds[0].title()}")
    return kinds[0] if kinds else None


def _unit(value):
    return min(max(float(value), 0.0), 1.0)


def _differs(socket, neutral):
    """Whether a socket is linked or set away from `neutral` (a number, an RGB triple, or
    None: any value is neutral)."""
    if socket is None:
        return False
    if socket.is_linked:
        return True
    if neutral is None:
        return False
    if isinstance(neutral, tuple):
        return any(abs(float(v) - n) > 1e-6 for v, n in zip(socket.default_value, neutral, strict=False))
    return abs(float(socket.default_value) - neutral) > 1e-6


def surface_of(material, warnings, textures=None):
    """Tandem's surface model of a Blender material (None: the default grey). `textures`,
    a TextureTable, receives the image of a textured Base Color."""
    if material is None:
        return SurfaceModel()
    node = _surface_node(material)
    if node is not None and node.type == "EMISSION":
        return _emission_surface(material, node, warnings, textures)
    if node is None or node.type != "BSDF_PRINCIPLED":
        if material.node_tree is not None and any(n.type == "OUTPUT_MATERIAL" for n in material.node_tree.nodes):
            warnings.append(
                f"material '{material.name}': only the Principled BSDF and Emission shaders are supported so far, "
                "using its viewport colour"
            )
        # No Principled BSDF to read: the material's viewport display settings, as
        # Blender's Workbench shows it (colour, metallic, and roughness, which shapes the
        # metal only: the base has no specular layer, as in Cycles' Diffuse BSDF).
        return SurfaceModel(
            base_color=tuple(material.diffuse_color[:3]),
            metallic=_unit(material.metallic),
            roughness=_unit(material.roughness),
        )
    notes = [label for name, neutral, label in UNMODELLED_INPUTS if _differs(node.inputs.get(name), neutral)]
    # A muted link leaves its input at the unlinked value, as Cycles reads it.
    linked = [name for name in VALUE_INPUTS if incoming(node.inputs[name]) is not None]
    values = {name: node.inputs[name].default_value for name in VALUE_INPUTS}
    base_color = tuple(values["Base Color"][:3])
    texture_of = {}  # input name -> texture index
    reads = []  # where each texture is read
    for name in ("Base Color", *TEXTURED_FACTORS, "Emission Color"):
        if name not in linked or textures is None:
            continue
        linked.remove(name)  # the texture table says what it cannot read
        found = textures.image_texture(material, name, incoming(node.inputs[name]), warnings)
        if found is not None:
            texture_of[name] = found[0]
            reads.append(found[1])
    normal_map = bump = None
    normal = node.inputs.get("Normal")
    if normal is not None and incoming(normal) is not None:
        if textures is None:
            notes.append("normal input")
        else:
            normal_map, bump = _normal_input(material, normal, textures, notes, warnings)
            reads.extend(found[3] for found in (normal_map, bump) if found is not None)
    owner = f"material '{material.name}'"
    uv_map = _one_map([r.uv_map for r in reads if r.uv_map is not None], owner, "its textures read", warnings)
    coordinates = _one_kind([r.coordinates for r in reads if r.coordinates is not None], owner, warnings)
    if "Base Color" in texture_of:
        base_color = (1.0, 1.0, 1.0)
    metallic = _unit(values["Metallic"])
    transmission = _unit(values["Transmission Weight"])
    roughness = _unit(values["Roughness"])
    multiscatter = node.distribution == "MULTI_GGX"
    specular_tint = tuple(float(c) for c in values["Specular Tint"][:3])
    if (metallic > 0.0 or transmission > 0.0) and any(abs(c - 1.0) > 1e-6 for c in specular_tint):
        # Cycles tints metal's F82 and glass's F0 by it too; Tandem only the specular layer.
        notes.append("specular tint on metal and glass")
    if notes:
        warnings.append(f"material '{material.name}': not modelled, left out: {', '.join(notes)}")
    if linked:
        warnings.append(
            f"material '{material.name}': only textures on the Base Color, Roughness, Metallic, Transmission, "
            f"Alpha, IOR, Specular IOR Level and Emission are read so far; using the unlinked values of "
            f"{', '.join(linked)}"
        )
    return SurfaceModel(
        base_color=base_color,
        base_color_texture=texture_of.get("Base Color", -1),
        roughness_texture=texture_of.get("Roughness", -1),
        metallic_texture=texture_of.get("Metallic", -1),
        transmission_texture=texture_of.get("Transmission Weight", -1),
        alpha_texture=texture_of.get("Alpha", -1),
        ior_texture=texture_of.get("IOR", -1),
        specular_ior_level_texture=texture_of.get("Specular IOR Level", -1),
        emission_strength_texture=texture_of.get("Emission Strength", -1),
        uv_map=uv_map,
        coordinates=coordinates,
        normal_map_texture=normal_map[0] if normal_map else -1,
        normal_map_strength=normal_map[1] if normal_map else 1.0,
        tangent_map=normal_map[2] if normal_map else None,
        bump_texture=bump[0] if bump else -1,
        bump_strength=bump[1] if bump else 1.0,
        bump_distance=bump[2] if bump else 0.0,
        metallic=metallic,
        transmission=transmission,
        ior=min(max(float(values["IOR"]), 1.0), 1000.0),
        roughness=roughness,
        alpha=_unit(values["Alpha"]),
        multiscatter=multiscatter,
        specular_ior_level=max(float(values["Specular IOR Level"]), 0.0),
        specular_tint=tuple(max(c, 0.0) for c in specular_tint),
        emission=_emitted(
            material,
            (1.0, 1.0, 1.0) if "Emission Color" in texture_of else values["Emission Color"],
            1.0 if "Emission Strength" in texture_of else values["Emission Strength"],
            warnings,
        ),
        emission_texture=texture_of.get("Emission Color", -1),
        emission_sampled=_emission_sampled(material),
        bump_map_correction=_bump_map_correction(material),
    )


class MaterialTable:
    """Maps Blender materials to indices of the native material arrays (0 = default)."""

    def __init__(self, warnings):
        self._warnings = warnings
        self.textures = TextureTable()
        self._index = {}
        self.surfaces = [SurfaceModel()]
        self.names = ["<default>"]

    def index_of(self, material):
        if material is None:
            return 0
        key = material.as_pointer()
        if key not in self._index:
            self._index[key] = len(self.surfaces)
            self.surfaces.append(surface_of(material, self._warnings, self.textures))
            self.names.append(material.name)
        return self._index[key]

    def slots_of(self, obj):
        """Material index per material slot of `obj` (at least one entry)."""
        slots = [self.index_of(slot.material) for slot in obj.material_slots]
        return np.array(slots or [0], dtype=np.uint32)

    def uv_map_of(self, obj, warnings):
        """The UV map `obj`'s textured materials read ("" = the active render map), or None
        when none of its materials has a texture (then no UVs are exported for it)."""
        maps = [self.surfaces[i].uv_map for i in self.slots_of(obj) if self.surfaces[i].uv_map is not None]
        return _one_map(maps, f"object '{obj.name}'", "its textures read", warnings)

    def tangent_map_of(self, obj, warnings):
        """The UV map whose tangents `obj`'s normal maps read ("" = the active render map),
        or None when none of its materials has a normal map (then no tangents are exported)."""
        maps = [self.surfaces[i].tangent_map for i in self.slots_of(obj) if self.surfaces[i].tangent_map is not None]
        return _one_map(maps, f"object '{obj.name}'", "its normal maps read the tangents of", warnings)

    @property
    def has_textures(self):
        return any(s.uv_map is not None or s.coordinates is not None for s in self.surfaces)

    def coordinate_kinds(self):
        """Per material index, the corner coordinates its textures read (None: none)."""
        return [s.coordinates for s in self.surfaces]

    def arrays(self):
        """The RenderJob keyword arguments of the table (textures only when one is used)."""

        def column(name, width=None):
            values = np.array([getattr(s, name) for s in self.surfaces], dtype=np.float32)
            return values.reshape(-1, width) if width else values

        arrays = {
            "base_colors": column("base_color", 3),
            "metallic": column("metallic"),
            "transmission": column("transmission"),
            "ior": column("ior"),
            "roughness": column("roughness"),
            "alpha": column("alpha"),
            "emission": column("emission", 3),
            "multiscatter": np.array([s.multiscatter for s in self.surfaces], dtype=bool),
            "specular_ior_level": column("specular_ior_level"),
            "specular_tint": column("specular_tint", 3),
            "emission_sampling": np.array([s.emission_sampled for s in self.surfaces], dtype=bool),
            "bump_map_correction": np.array([s.bump_map_correction for s in self.surfaces], dtype=bool),
        }
        if self.has_textures:
            arrays["textures"] = self.textures.entries
            arrays["base_color_texture"] = np.array([s.base_color_texture for s in self.surfaces], np.int32)
            arrays["emission_texture"] = np.array([s.emission_texture for s in self.surfaces], np.int32)
            arrays["factor_textures"] = {
                key: np.array([getattr(s, f"{key}_texture") for s in self.surfaces], np.int32)
                for key in TEXTURED_FACTORS.values()
            }
            if any(s.bump_texture >= 0 for s in self.surfaces):
                arrays["bump"] = {
                    "texture": np.array([s.bump_texture for s in self.surfaces], np.int32),
                    "strength": column("bump_strength"),
                    "distance": column("bump_distance"),
                }
            if any(s.normal_map_texture >= 0 for s in self.surfaces):
                arrays["normal_map"] = {
                    "texture": np.array([s.normal_map_texture for s in self.surfaces], np.int32),
                    "strength": np.array([s.normal_map_strength for s in self.surfaces], np.float32),
                }
        return arrays
