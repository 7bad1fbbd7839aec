"""The Tandem RenderEngine: a thin class; export and the render loop live elsewhere."""

import traceback

import bpy

from . import passes, session
from .export import ExportError
from .viewport import view_draw as draw_viewport
from .viewport import view_update as update_viewport


class TandemRenderEngine(bpy.types.RenderEngine):
    bl_idname = "TANDEM"
    bl_label = "Tandem"
    # Material previews would need their own scene export path; Blender falls back to
    # its own preview renderer for engines that opt out.
    bl_use_preview = False

    # Rendered viewport shading (addon/viewport.py): export what changed, draw the progressive image.
    def view_update(self, context, depsgraph):
        update_viewport(self, context, depsgraph)

    def view_draw(self, context, depsgraph):
        draw_viewport(self, context, depsgraph)

    def render(self, depsgraph):
        try:
            session.render_frame(self, depsgraph)
        except ExportError as error:
            session.report(self, "ERROR", f"Tandem: {error}")
        except MemoryError as error:
            reason = str(error) or "not enough memory for this scene"
            session.report(self, "ERROR", f"Tandem ran out of memory: {reason}")
        except (ValueError, RuntimeError) as error:
            session.report(self, "ERROR", f"Tandem failed: {error}")
        except Exception as error:
            # A bug in Tandem ends in an error report (and its traceback), not a render that just stops.
            traceback.print_exc()
            session.report(self, "ERROR", f"Tandem internal error: {type(error).__name__}: {error} (see the console)")

    def update_render_passes(self, scene=None, renderlayer=None):
        passes.register(self, scene, renderlayer)


def register():
    bpy.utils.register_class(TandemRenderEngine)


def unregister():
    bpy.utils.unregister_class(TandemRenderEngine)
