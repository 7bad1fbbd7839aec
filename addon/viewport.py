"""Rendered viewport shading: the engine's view_update and view_draw.

``view_update`` reads what changed in the depsgraph into the export cache (only what
changed is re-exported; see export/changes.py and export/cache.py) and builds a new
native scene only when the triangles changed. ``view_draw`` reads the 3D view's camera,
(re)starts the native RenderJob when the camera, the size, the settings or the export
changed, takes the tiles it has finished, and draws the latest progressive image; it asks
for another redraw while the render refines. Each restart first renders a quick preview
(one sample at a quarter of the resolution), then the progressive render proper, whose
first pass is drawn over the preview, scaled up, until it covers the whole view.

Nothing here runs without a view: the ``gpu`` module (absent in background mode) is
imported only to draw. Errors never escape into Blender: they end up in the status line
(and one report per message) and the view draws nothing.
"""

import itertools
import math
import time
import traceback

import numpy as np

import tandem_core

from .export import ExportError
from .export.cache import ExportCache
from .export.changes import Changes, classify_updates
from .export.viewport_camera import camera_key, view_clip, viewport_camera

# The quick first render after a change: 1 / PREVIEW_DIVIDER of the resolution, 1 sample.
PREVIEW_DIVIDER = 4
# A view smaller than this (pixels, both sides) skips the preview.
PREVIEW_MIN_SIDE = 64

_versions = itertools.count(1)


class ProgressiveBuffer:
    """The latest full RGBA float image of a progressive render, assembled from its tiles.

    Tiles are (x, y, w, h, rgba[h, w, 4], samples) as RenderJob.wait_tiles returns them,
    rows bottom-up; `samples` is the count every pixel has reached (0 until the first pass
    has covered the image). `version` changes with every change of the image."""

    def __init__(self, width=0, height=0):
        self.restart(width, height)

    def restart(self, width, height, base=None):
        """Clears the image for a new render of width x height; `base` (an RGBA image of any
        size, e.g. a preview) fills it, scaled, until tiles replace it."""
        self.width, self.height = int(width), int(height)
        self.image = np.zeros((self.height, self.width, 4), np.float32)
        if base is not None and base.size and self.image.size:
            rows = np.minimum(np.arange(self.height) * base.shape[0] // self.height, base.shape[0] - 1)
            cols = np.minimum(np.arange(self.width) * base.shape[1] // self.width, base.shape[1] - 1)
            self.image[:] = base[rows][:, cols]
        self._samples = np.zeros((self.height, self.width), np.uint32)
        self.samples = 0
        self.tiles_received = 0
        self.has_base = base is not None
        self.version = next(_versions)

    def add_tiles(self, tiles):
        """Writes tiles into the image; returns how many there were."""
        for tile in tiles:
            x, y, w, h, rgba, samples = tile[:6]  # (a 7th item, the render passes, is not shown)
            self.image[y : y + h, x : x + w] = rgba
            self._samples[y : y + h, x : x + w] = samples
        if tiles:
            self.tiles_received += len(tiles)
            self.samples = int(self._samples.min()) if self._samples.size else 0
            self.version = next(_versions)
        return len(tiles)

    @property
    def complete(self):
        """Whether every pixel has at least one pass of this render."""
        return self.samples > 0

    @property
    def showable(self):
        """Whether the image has anything to show: tiles of this render, or a base under them."""
        return self.tiles_received > 0 or self.has_base

    def pixels(self):
        """The image as one flat float32 array, rows bottom-up (a GPU texture's layout)."""
        return self.image.reshape(-1)


def _threads(scene):
    render = scene.render
    return render.threads if render.threads_mode == "FIXED" else 0


def viewport_settings(scene):
    """The RenderJob settings of the viewport, as a sorted tuple of (keyword, value)."""
    settings = scene.tandem
    return tuple(
        sorted(
            {
                "samples": int(settings.viewport_samples),
                "seed": int(settings.seed),
                "threads": int(_threads(scene)),
                "tile_size": int(settings.tile_size),
                "transparent_background": bool(scene.render.film_transparent),
                "strategy": str(settings.strategy),
                "max_depth": int(settings.max_depth),
                "ao_samples": int(settings.ao_samples),
                "ao_distance": float(settings.ao_distance),
                "gi_bounces": int(settings.gi_bounces),
                "noise_threshold": float(settings.noise_threshold),
            }.items()
        )
    )


class ViewportSession:
    """One rendered 3D view: its export cache, native scene, running job and image."""

    def __init__(self, preview_divider=PREVIEW_DIVIDER):
        self.cache = ExportCache()
        self.native_scene = None
        self.scene_builds = 0  # native scenes (and so trees) built
        self.restarts = 0  # jobs started (previews included)
        self.export_version = 0  # bumped by every update that changed what the render takes
        self.preview_divider = preview_divider
        self.job = None
        self.stage = None  # 'preview' or 'final': what the running job renders
        self.camera = None  # the CameraExport of the current render
        self.size = (0, 0)  # its width and height
        self.settings = {}  # its RenderJob settings
        self.buffer = ProgressiveBuffer()  # the image of the final stage
        self.error = None  # the message of a failed update: nothing is drawn until the next one
        self.reported = None  # the last error message reported (each is reported once)
        self.last_changes = Changes()
        self._preview = None  # the image of the preview stage
        self._key = None  # what the current render is of: (export version, camera, size, settings)
        self._wanted = None  # the arguments of a deferred restart
        # (export version, settings) of renders that finished a pass on the current native
        # scene: the trees those need are built, so a new view of them can start at once.
        self._warm = set()

    # -- view_update -------------------------------------------------------------------

    def update(self, depsgraph, updates=()):
        """Re-exports what `updates` changed (everything on the first call and after an
        error). Raises ExportError and the like; the session then exports all again.
        Returns the Changes."""
        changes = classify_updates(updates)
        if not self.cache.ready:
            changes.full = True
        self.last_changes = changes
        try:
            refresh = self.cache.update(depsgraph, changes)
            if refresh.geometry:
                mesh = self.cache.mesh
                self.stop()  # the old job renders the old triangles: free its threads first
                self.native_scene = tandem_core.Scene(mesh.vertices, mesh.indices)
                self.scene_builds += 1
                self._warm.clear()
        except BaseException:
            self.stop()
            self.native_scene = None
            self._key = None
            raise
        self.error = None
        if refresh.geometry or refresh.shading:
            self.export_version += 1  # the next sync restarts the render
        return changes

    # -- view_draw ---------------------------------------------------------------------

    def sync(self, camera, width, height, settings):
        """Restarts the render if the camera, the size, the settings or the export changed.
        Returns 'started', 'deferred' or 'running'.

        The trees are built lazily by the first pass of a job, and cancelling a job cancels
        its builds. So until some render of the same export and settings (what decides the
        trees needed; the camera does not) has finished a pass, a restart waits for the
        running job's first pass: else a moving view on a large scene would never get
        past the build. Once the trees are there, every change restarts at once."""
        if self.native_scene is None:
            return "running"
        settings = tuple(settings)
        key = (self.export_version, camera_key(camera), int(width), int(height), settings)
        if key == self._key:
            self._wanted = None
            return "running"
        if self.job is not None and (key[0], settings) not in self._warm and not self._first_pass_done():
            self._wanted = (key, camera, width, height, settings)
            return "deferred"
        self._restart(key, camera, width, height, settings)
        return "started"

    def _first_pass_done(self):
        stats = self.job.stats()
        if stats["passes"]:
            self._warm.add((self._key[0], self._key[4]))
            return True
        return stats["finished"]

    def _restart(self, key, camera, width, height, settings):
        self.stop()
        self._key = key
        self._wanted = None
        self.camera = camera
        self.size = (int(width), int(height))
        self.settings = dict(settings)
        self.buffer.restart(*self.size)
        divider = self.preview_divider
        if divider and divider > 1 and min(self.size) >= PREVIEW_MIN_SIDE:
            preview = (math.ceil(self.size[0] / divider), math.ceil(self.size[1] / divider))
            self._preview = ProgressiveBuffer(*preview)
            self._start_job(preview, dict(self.settings, samples=1, noise_threshold=0.0), "preview")
        else:
            self._preview = None
            self._start_job(self.size, self.settings, "final")

    def _start_job(self, size, settings, stage):
        width, height = size
        self.job = tandem_core.RenderJob(
            self.native_scene,
            width=width,
            height=height,
            camera=self.camera.as_dict(),
            time_limit=0.0,
            **self.cache.job_inputs(),
            **settings,
        )
        self.stage = stage
        self.restarts += 1
        self.job.start()

    def poll(self):
        """Takes the tiles the job has finished into the image (never waits). Returns
        whether the render is still refining: the view should draw again."""
        if self.job is None:
            return False
        tiles = self.job.wait_tiles(0.0)
        stats = self.job.stats()
        if stats["error"]:
            self.stop()
            raise RuntimeError(stats["error"])
        (self._preview if self.stage == "preview" else self.buffer).add_tiles(tiles)
        if self._first_pass_done() and self._wanted is not None:
            self._restart(*self._wanted)
            return True
        if not stats["finished"] or tiles:
            return True
        if self.stage == "preview" and not stats["cancelled"]:
            # The final render starts over the preview, scaled up, until its first pass is in.
            self.job.join()
            self.buffer.restart(*self.size, base=self._preview.image)
            self._start_job(self.size, self.settings, "final")
            return True
        return False

    def finish(self, timeout=60.0):
        """Polls until the render is done (for scripts and tests; the viewport polls per draw)."""
        deadline = time.perf_counter() + timeout
        while self.poll():
            if time.perf_counter() > deadline:
                raise TimeoutError(f"the viewport render did not finish in {timeout} s")
            time.sleep(0.005)

    def stop(self):
        """Cancels the running job and waits for its threads (well under 100 ms)."""
        job, self.job = self.job, None
        if job is not None:
            job.cancel()
            job.join()

    def status(self):
        """The status line text."""
        if self.error:
            return self.error
        if self.job is None:
            return "Tandem | viewport"
        warnings = self.cache.warnings
        head = "Tandem | viewport" + (f" | {len(warnings)} warnings, first: {warnings[0]}" if warnings else "")
        if self.stage == "preview":
            return f"{head} | preview"
        stats = self.job.stats()
        text = f"{head} | {self.buffer.samples}/{self.settings['samples']} spp"
        if stats["passes"]:
            last = stats["passes"][-1]
            text += f" | {last['seconds']:.2f} s"
            if last["estimated_error"] is not None:
                text += f" | est. error {100.0 * last['estimated_error']:.2f} %"
        if stats["finished"]:
            text += f" | done ({stats['stop_reason']})"
        return text


def describe_failure(error):
    """The status line and report text of an exception in the viewport."""
    if isinstance(error, ExportError):
        return f"Tandem: {error}"
    if isinstance(error, MemoryError):
        return f"Tandem ran out of memory: {error or 'not enough memory for this scene'}"
    if isinstance(error, (ValueError, RuntimeError, TimeoutError)):
        return f"Tandem failed: {error}"
    traceback.print_exception(error)
    return f"Tandem internal error: {type(error).__name__}: {error} (see the console)"


# -- the RenderEngine side ---------------------------------------------------------------


def session_of(engine):
    """The engine's ViewportSession (made on first use). It lives as long as the engine
    instance: when Blender frees the engine, the RenderJob's destructor cancels and joins."""
    session = getattr(engine, "_tandem_viewport", None)
    if session is None:
        session = ViewportSession()
        engine._tandem_viewport = session
        engine._tandem_display = Display()
    return session


def _show_error(engine, session, error):
    """Stops the render and shows what went wrong: in the status line, and once per
    message as a report. Returns the message."""
    session.stop()
    display = getattr(engine, "_tandem_display", None)
    if display is not None:
        display.texture = None  # not the image from before the error once it is fixed
    message = describe_failure(error)
    if message != session.reported:
        session.reported = message
        try:
            engine.report({"ERROR"}, message)
        except Exception:  # a report must not become the error
            print(message)
    engine.update_stats("", message)
    return message


def view_update(engine, context, depsgraph):
    """RenderEngine.view_update: re-export what changed. After an error the view draws
    nothing until an update succeeds."""
    session = session_of(engine)
    try:
        session.update(depsgraph, depsgraph.updates)
        session.reported = None
    except Exception as error:
        session.error = _show_error(engine, session, error)
    engine.tag_redraw()


def view_draw(engine, context, depsgraph):
    """RenderEngine.view_draw: restart the render if the view changed, take its new tiles,
    draw the latest image, and ask for the next draw while the render refines."""
    session = session_of(engine)
    region = context.region
    if session.error or region is None or region.width < 1 or region.height < 1:
        return
    scene = depsgraph.scene
    try:
        pixel_size = max(1, int(engine.get_preview_pixel_size(scene)))
        width, height = math.ceil(region.width / pixel_size), math.ceil(region.height / pixel_size)
        region_data = context.region_data
        clip = view_clip(region_data, getattr(context, "space_data", None), scene)
        camera = viewport_camera(region_data, clip)
        session.sync(camera, width, height, viewport_settings(scene))
        refining = session.poll()
        engine.update_stats("", session.status())
    except Exception as error:
        # A bad view or a failed render: tried again on the next draw (a new view), drawn as nothing.
        _show_error(engine, session, error)
        return
    try:
        engine._tandem_display.draw(engine, scene, session, region.width, region.height)
    except Exception as error:
        traceback.print_exception(error)
    if refining:
        engine.tag_redraw()


class Display:
    """The GPU texture of the shown image; uploaded again when the image changes."""

    def __init__(self):
        self.texture = None
        self.version = None

    def draw(self, engine, scene, session, width, height):
        import gpu  # not in background mode: imported only to draw
        from gpu_extras.presets import draw_texture_2d

        buffer = session.buffer
        if buffer.showable and buffer.version != self.version:
            pixels = gpu.types.Buffer("FLOAT", buffer.width * buffer.height * 4, buffer.pixels())
            self.texture = gpu.types.GPUTexture((buffer.width, buffer.height), format="RGBA16F", data=pixels)
            self.version = buffer.version
        if self.texture is None:
            return  # until the first image: the view stays empty, as Cycles' does
        gpu.state.blend_set("ALPHA_PREMULT")
        engine.bind_display_space_shader(scene)
        draw_texture_2d(self.texture, (0, 0), width, height)
        engine.unbind_display_space_shader()
        gpu.state.blend_set("NONE")
