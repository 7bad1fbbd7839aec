"""The render passes besides Combined: Blender's names for them (Cycles' names, channels
and types), which ones a view layer asks for, and their declaration to Blender."""

from typing import NamedTuple


class RenderPass(NamedTuple):
    toggle: str  # the ViewLayer property that turns it on
    name: str  # Blender's pass name, as Cycles 5.x registers it (so compositor setups carry over)
    channels: int
    chan_id: str
    type: str
    native: str  # its name in tandem_core.RenderJob(passes=...)


PASSES = (
    RenderPass("use_pass_z", "Depth", 1, "Z", "VALUE", "depth"),
    RenderPass("use_pass_normal", "Normal", 3, "XYZ", "VECTOR", "normal"),
    RenderPass("use_pass_ambient_occlusion", "Ambient Occlusion", 3, "RGB", "COLOR", "ao"),
)
BY_NATIVE_NAME = {p.native: p for p in PASSES}


def enabled(view_layer):
    """The passes besides Combined that `view_layer` turns on."""
    return [p for p in PASSES if getattr(view_layer, p.toggle)]


def register(engine, scene, view_layer):
    """RenderEngine.update_render_passes: declares Combined and the passes that are on, so
    the compositor and the render result offer them."""
    engine.register_pass(scene, view_layer, "Combined", 4, "RGBA", "COLOR")
    for p in enabled(view_layer):
        engine.register_pass(scene, view_layer, p.name, p.channels, p.chan_id, p.type)


def add_to_result(engine, view_layer):
    """Adds the passes that are on to the render result before its first begin_result. With
    update_render_passes declared, Blender 5.0 already adds them (adding one twice keeps one);
    without that declaration begin_result would hold only Combined."""
    for p in enabled(view_layer):
        engine.add_pass(p.name, p.channels, p.chan_id, layer=view_layer.name)
