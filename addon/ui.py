"""Render Properties panels, and the stock panels that apply to Tandem."""

import bpy

from .engine import TandemRenderEngine

ENGINE_ID = TandemRenderEngine.bl_idname

# Stock panels written for other engines that describe data Tandem reads the same way.
STOCK_PANELS = (
    "DATA_PT_context_camera",
    "DATA_PT_lens",
    "DATA_PT_camera",
    "DATA_PT_camera_display",
    "DATA_PT_context_light",
    "DATA_PT_light",
    "DATA_PT_context_mesh",
    "MATERIAL_PT_context_material",
    "WORLD_PT_context_world",
    "RENDER_PT_format",
    "RENDER_PT_frame_range",
    "RENDER_PT_output",
    "VIEWLAYER_PT_context_layer",
    "VIEWLAYER_PT_layer",
)


class TandemPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    COMPAT_ENGINES = {ENGINE_ID}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES


class RENDER_PT_tandem_sampling(TandemPanel, bpy.types.Panel):
    bl_label = "Sampling"

    def draw(self, context):
        settings = context.scene.tandem
        layout = self.layout
        layout.use_property_split = True
        layout.prop(settings, "samples")
        layout.prop(settings, "viewport_samples")
        layout.prop(settings, "time_limit")
        layout.prop(settings, "noise_threshold")
        layout.prop(settings, "seed")


class RENDER_PT_tandem_light_paths(TandemPanel, bpy.types.Panel):
    bl_label = "Light Paths"

    def draw(self, context):
        settings = context.scene.tandem
        layout = self.layout
        layout.use_property_split = True
        layout.prop(settings, "max_depth")
        layout.prop(settings, "gi_bounces")
        layout.prop(settings, "ao_samples")
        row = layout.row()
        row.enabled = settings.ao_samples > 0 or context.view_layer.use_pass_ambient_occlusion
        row.prop(settings, "ao_distance")


class RENDER_PT_tandem_performance(TandemPanel, bpy.types.Panel):
    bl_label = "Performance"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(context.scene.tandem, "strategy")
        layout.prop(context.scene.tandem, "tile_size")
        layout.prop(context.scene.render, "threads_mode", text="Threads")
        row = layout.row()
        row.enabled = context.scene.render.threads_mode == "FIXED"
        row.prop(context.scene.render, "threads")


class VIEWLAYER_PT_tandem_passes(TandemPanel, bpy.types.Panel):
    bl_label = "Passes"
    bl_context = "view_layer"

    def draw(self, context):
        view_layer = context.view_layer
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        column = layout.column(heading="Include")
        column.prop(view_layer, "use_pass_combined")
        column.prop(view_layer, "use_pass_z")
        column.prop(view_layer, "use_pass_normal")
        column.prop(view_layer, "use_pass_ambient_occlusion", text="Ambient Occlusion")
        row = layout.row()
        row.active = view_layer.use_pass_ambient_occlusion
        row.prop(context.scene.tandem, "ao_distance")


CLASSES = (
    RENDER_PT_tandem_sampling,
    RENDER_PT_tandem_light_paths,
    RENDER_PT_tandem_performance,
    VIEWLAYER_PT_tandem_passes,
)


def _stock_panels():
    for name in STOCK_PANELS:
        panel = getattr(bpy.types, name, None)
        if panel is not None and hasattr(panel, "COMPAT_ENGINES"):
            yield panel


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    for panel in _stock_panels():
        panel.COMPAT_ENGINES.add(ENGINE_ID)


def unregister():
    for panel in _stock_panels():
        panel.COMPAT_ENGINES.discard(ENGINE_ID)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
