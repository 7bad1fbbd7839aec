"""`build.py render`: renders a scene through the Tandem engine in headless Blender."""

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import bpy  # noqa: E402

import addon  # noqa: E402
from addon import session  # noqa: E402
from tools.blender_scenes import load_render_scene  # noqa: E402


def parse_resolution(text):
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"resolution must look like 640x480, got '{text}'") from None
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError("resolution must be positive")
    return width, height


PASS_CHOICES = ("depth", "normal", "ao")
# The view layer toggle of each pass (addon/passes.py has Blender's names for them).
PASS_TOGGLES = {"depth": "use_pass_z", "normal": "use_pass_normal", "ao": "use_pass_ambient_occlusion"}


def parse_passes(text):
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in PASS_CHOICES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"passes must be a comma-separated list of {', '.join(PASS_CHOICES)}, got '{text}'"
        )
    return list(dict.fromkeys(names))


def parse_frames(text):
    """'1-3' -> [1, 2, 3]; '1,4,7' -> [1, 4, 7]; ranges and single frames may mix."""
    frames = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part[1:]:
                split = part.index("-", 1)
                first, last = int(part[:split]), int(part[split + 1 :])
                if last < first:
                    raise ValueError
                frames.extend(range(first, last + 1))
            else:
                frames.append(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(f"frames must look like 1-3 or 1,4,7, got '{text}'") from None
    return list(dict.fromkeys(frames))


def set_output_format(image, suffix, multilayer):
    """PNG (RGBA 8-bit) or 32-bit float EXR; a multilayer EXR (every pass) with `multilayer`."""
    # Blender 5.0+ picks the multilayer EXR as a media type; single images are another one.
    has_media_type = "media_type" in image.bl_rna.properties
    multilayer = multilayer and suffix == ".exr"
    if has_media_type:
        image.media_type = "MULTI_LAYER_IMAGE" if multilayer else "IMAGE"
    if suffix == ".png":
        image.file_format = "PNG"
        image.color_mode = "RGBA"
        return
    image.file_format = "OPEN_EXR_MULTILAYER" if multilayer else "OPEN_EXR"
    image.color_depth = "32"


def save_passes_beside(scene, path):
    """Writes the last render's passes as a multilayer EXR (for a PNG output, which holds
    only Combined)."""
    image = scene.render.image_settings
    set_output_format(image, ".exr", multilayer=True)
    try:
        bpy.data.images["Render Result"].save_render(str(path), scene=scene)
    finally:
        set_output_format(image, ".png", multilayer=False)


def write_trace(path, stats):
    """The render's error-against-time trace: samples, seconds, estimated error, rays per pass."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = stats["passes"]
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps(rows, indent=1) + "\n")
        return
    lines = ["samples,seconds,estimated_error,rays"]
    for r in rows:
        error = "" if r["estimated_error"] is None else f"{r['estimated_error']:.6g}"
        lines.append(f"{r['samples']},{r['seconds']:.6f},{error},{r['rays']}")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="build.py render", description=__doc__)
    parser.add_argument("scene", nargs="?", default="demo", help="built-in name, .obj or .blend (default: demo)")
    parser.add_argument(
        "-o",
        "--output",
        default=None,
        help="output image, .png or .exr; with --frames, #### in it becomes the frame number "
        "(default: results/NAME.png, or results/NAME_####.png with --frames)",
    )
    parser.add_argument(
        "--frames",
        type=parse_frames,
        default=None,
        help="render these frames (1-3, 1,4,7) of the scene's animation, each to its own numbered file",
    )
    parser.add_argument(
        "--passes",
        type=parse_passes,
        default=None,
        help="render passes besides Combined: depth,normal,ao (an .exr output becomes a multilayer EXR "
        "with all of them; beside a .png they go to NAME_passes.exr)",
    )
    parser.add_argument("--resolution", type=parse_resolution, default=None, help="WxH (default: the scene's)")
    parser.add_argument("--samples", type=int, default=None, help="samples per pixel (default: the scene's)")
    parser.add_argument("--threads", type=int, default=0, help="render threads (default: all cores)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--scenes-dir", default=None, help="folder with the shared OBJ scenes")
    parser.add_argument(
        "--strategy", choices=("coupled", "bsp", "bvh"), default=None, help="which tree traces which rays"
    )
    parser.add_argument("--max-depth", type=int, default=None, help="reflection/refraction levels (0-8)")
    parser.add_argument("--ao-samples", type=int, default=None, help="AO rays per shading point (0 = off)")
    parser.add_argument("--ao-distance", type=float, default=None, help="AO ray length in scene units")
    parser.add_argument("--gi-bounces", type=int, default=None, help="diffuse GI bounces (0 = off)")
    parser.add_argument("--time-limit", type=float, default=None, help="stop after this many seconds (0 = none)")
    parser.add_argument(
        "--noise-threshold", type=float, default=None, help="stop once the estimated relative error is below this"
    )
    parser.add_argument("--stats-json", default=None, help="write the render statistics to this JSON file")
    parser.add_argument(
        "--trace", default=None, help="write the error-against-time trace (one row per pass) to this .csv or .json"
    )
    args = parser.parse_args(argv)

    addon.register()
    try:
        scene = load_render_scene(args.scene, args.scenes_dir)
    except (FileNotFoundError, ValueError, RuntimeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    scene.render.engine = "TANDEM"
    if args.resolution:
        scene.render.resolution_x, scene.render.resolution_y = args.resolution
        scene.render.resolution_percentage = 100
    if args.samples is not None:
        scene.tandem.samples = args.samples
    elif args.scene == "demo" or not args.scene.endswith(".blend"):
        scene.tandem.samples = 4
    if args.seed is not None:
        scene.tandem.seed = args.seed
    options = ("strategy", "max_depth", "ao_samples", "ao_distance", "gi_bounces", "time_limit", "noise_threshold")
    for option in options:
        value = getattr(args, option)
        if value is not None:
            try:
                setattr(scene.tandem, option, value)
            except (TypeError, ValueError) as error:
                print(f"error: --{option.replace('_', '-')}: {error}", file=sys.stderr)
                return 2
    if args.threads > 0:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = args.threads

    if args.passes:
        for view_layer in scene.view_layers:
            for pass_name in args.passes:
                setattr(view_layer, PASS_TOGGLES[pass_name], True)

    name = Path(args.scene).stem
    default_name = f"{name}_####.png" if args.frames else f"{name}.png"
    output = Path(args.output) if args.output else ROOT / "results" / default_name
    output = output.resolve()
    suffix = output.suffix.lower()
    if suffix not in (".png", ".exr"):
        print(f"error: output must end in .png or .exr, got '{output.name}'", file=sys.stderr)
        return 2
    if args.frames and "#" not in output.name:
        # As Blender does for animations: the frame number goes after the name.
        output = output.with_name(f"{output.stem}####{output.suffix}")
    output.parent.mkdir(parents=True, exist_ok=True)
    set_output_format(scene.render.image_settings, suffix, multilayer=bool(args.passes))
    scene.render.use_file_extension = False

    frames = []
    for frame in args.frames or [None]:
        path = output
        if frame is not None:
            scene.frame_set(frame)
            # Blender's own rule for animation outputs: the last run of # becomes the
            # zero-padded frame number (a still render writes its path as it is).
            scene.render.filepath = str(output)
            path = Path(scene.render.frame_path(frame=frame))
        scene.render.filepath = str(path)
        session.LAST_STATS.clear()
        bpy.ops.render.render(write_still=True)
        stats = dict(session.LAST_STATS)
        if not stats or not path.exists():
            print("error: the render did not complete (see the messages above)", file=sys.stderr)
            return 1
        written = [path]
        if args.passes and suffix == ".png":
            written.append(path.with_name(f"{path.stem}_passes.exr"))
            save_passes_beside(scene, written[-1])
        frames.append({"frame": scene.frame_current, "outputs": [str(p) for p in written], "stats": stats})
        if frame is not None:
            print(
                f"Tandem: frame {scene.frame_current}: {stats['samples']} spp, render {stats['render_seconds']:.3f} s, "
                f"wrote {', '.join(str(p) for p in written)}"
            )
    stats = frames[-1]["stats"]
    output = Path(frames[-1]["outputs"][0])
    print(
        f"Tandem: {name}: {stats['triangles']:,} triangles ({stats['instances']} instances), "
        f"{stats['width']}x{stats['height']}, {stats['samples']} of {stats['samples_requested']} spp "
        f"(stopped by {stats['stop_reason']}), {stats['threads']} threads, strategy {stats['strategy']}\n"
        f"  export {stats['export_seconds']:.3f} s, trees: {session.describe_trees(stats)}, "
        f"render {stats['render_seconds']:.3f} s, {stats['mrays_per_s']:.2f} Mrays/s overall"
    )
    for ray_type, t in stats["ray_types"].items():
        print(
            f"  {ray_type:>9}: {t['rays']:>12,} rays, {t['mrays_per_s']:7.2f} Mrays/s per thread "
            f"({t['tree']} {t['mode']})"
        )
    for reason in stats["left_out"]:
        print(f"  left out: {reason}")
    print(f"  passes: {', '.join(stats['passes_computed'])}")
    for k, p in enumerate(stats["passes"], 1):
        error = session.describe_error(p["estimated_error"])
        print(f"  pass {k}: {p['samples']:>6} spp at {p['seconds']:8.3f} s: {error}")
    print(f"  {session.describe_error(stats['estimated_error'])} (relative RMS, from even/odd half-sample images)")
    for written in frames[-1]["outputs"] if not args.frames else [p for f in frames for p in f["outputs"]]:
        print(f"  wrote {written}")
    if args.stats_json:
        path = Path(args.stats_json)
        path.parent.mkdir(parents=True, exist_ok=True)
        record = dict(stats)
        if args.frames:  # the last frame's statistics, and every frame's own
            record["frames"] = [{"frame": f["frame"], "outputs": f["outputs"], **f["stats"]} for f in frames]
        path.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
        print(f"  wrote {path}")
    if args.trace:
        write_trace(Path(args.trace), stats)
        print(f"  wrote {args.trace}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
