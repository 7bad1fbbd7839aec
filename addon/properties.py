"""Render settings stored on the scene as ``scene.tandem``."""

import bpy


class TandemRenderSettings(bpy.types.PropertyGroup):
    samples: bpy.props.IntProperty(
        name="Samples",
        description="Samples per pixel (stratified low-discrepancy jitter over the pixel)",
        default=16,
        min=1,
        soft_max=4096,
        max=1 << 20,
    )
    viewport_samples: bpy.props.IntProperty(
        name="Viewport Samples",
        description="Samples per pixel of the rendered viewport (it refines in passes of 2, 4, 8, ... up to this)",
        default=64,
        min=1,
        soft_max=4096,
        max=1 << 20,
    )
    time_limit: bpy.props.FloatProperty(
        name="Time Limit",
        description="Stop rendering after this many seconds, the tiles keeping the samples they have (0 = none)",
        default=0.0,
        min=0.0,
        subtype="TIME_ABSOLUTE",
        unit="TIME_ABSOLUTE",
    )
    noise_threshold: bpy.props.FloatProperty(
        name="Noise Threshold",
        description="Stop after the pass whose estimated relative RMS error falls below this (0 = none)",
        default=0.0,
        min=0.0,
        max=1.0,
        precision=4,
    )
    seed: bpy.props.IntProperty(
        name="Seed",
        description="Seed of the sample pattern; the image depends only on it, not on threads or tiles",
        default=0,
        min=0,
    )
    strategy: bpy.props.EnumProperty(
        name="Strategy",
        description="Which acceleration tree traces which rays (the image is the same for all three)",
        items=(
            (
                "coupled",
                "Coupled",
                "BVH bundles for camera, shadow and coherent secondary rays; "
                "kd-tree (BSP) packets for the other secondary, AO and GI rays",
            ),
            ("bvh", "BVH only", "One bounding volume hierarchy for all rays"),
            ("bsp", "BSP only", "One SAH kd-tree for all rays"),
        ),
        default="coupled",
    )
    max_depth: bpy.props.IntProperty(
        name="Max Depth",
        description="Levels of ideal reflection and refraction rays (mirror and glass materials)",
        default=1,
        min=0,
        max=8,
    )
    ao_samples: bpy.props.IntProperty(
        name="AO Samples",
        description="Ambient occlusion rays per shading point and sample; the world lights what they reach (0 = off)",
        default=0,
        min=0,
        max=256,
    )
    ao_distance: bpy.props.FloatProperty(
        name="AO Distance",
        description="Length of the ambient occlusion rays, of the shading and of the AO pass",
        default=10.0,
        min=1e-6,
        soft_max=1000.0,
        subtype="DISTANCE",
    )
    gi_bounces: bpy.props.IntProperty(
        name="GI Bounces",
        description="Diffuse global illumination bounces (0 = direct light only)",
        default=0,
        min=0,
        max=16,
    )
    tile_size: bpy.props.IntProperty(
        name="Tile Size",
        description="Side of the square tiles the image is rendered and streamed in",
        default=32,
        min=8,
        max=1024,
    )


def register():
    bpy.utils.register_class(TandemRenderSettings)
    bpy.types.Scene.tandem = bpy.props.PointerProperty(type=TandemRenderSettings)


def unregister():
    del bpy.types.Scene.tandem
    bpy.utils.unregister_class(TandemRenderSettings)
