"""The ``usdhand`` command line: argument parsing only; every verb calls the library.

Exit codes: 0 ok, 1 a check failed, 2 bad input or usage, 3 an internal error (a bug),
130 interrupted. Each failure prints one line on stderr (``--debug`` shows the traceback).
Only light modules load before :func:`main` has installed the signal handlers; each verb
imports what it needs.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import traceback
import warnings
from pathlib import Path

from usdhand.diagnostics import filtered_stderr
from usdhand.fileio import interrupt
from usdhand.frames import MAX_FRAMES

EXIT_OK, EXIT_CHECK, EXIT_INPUT, EXIT_BUG, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def _cmd_sample(args) -> int:
    from usdhand.samplehand.hand import make_sample_hand  # lazy: start-up time
    from usdhand.usd.authoring import write_sample  # lazy: start-up time

    out = write_sample(make_sample_hand(args.vertices, args.side), args.output)
    print(f"wrote {out} ({args.side} sample hand, ~{args.vertices} vertices)")
    return EXIT_OK


def _cmd_rig(args) -> int:
    from usdhand.usd.authoring import rig_file  # lazy: start-up time

    report = rig_file(args.input, args.output, weights=args.weights, joint_map=args.joint_map,
                      prim_path=args.prim, creases=args.creases,
                      crease_depth_mm=args.crease_depth, no_creases=args.no_creases,
                      joints=args.joints)
    rig = report.rig
    palm = f", {len(rig.palm.vertices)} on the palm surface" if rig.palm is not None else ""
    creases = ""
    if rig.creases is not None:
        creases = f", {int((rig.creases.vertex_depth > 0).sum())} crease vertices"
    print(f"wrote {report.output}: {rig.frame.side} hand {report.prim}, {rig.n_points} "
          f"vertices bound to {len(rig.sweeps)} sweeps ({rig.weight_method} weights){palm}"
          f"{creases}; stack {', '.join(rig.deformers)}")
    return EXIT_OK


def _cmd_creases(args) -> int:
    from usdhand.usd.authoring import write_crease_template  # lazy: start-up time

    out = write_crease_template(args.input, args.template, args.size, args.prim)
    print(f"wrote {out}: the palm's (u, v) square; paint creases in white, then "
          f"`usdhand rig INPUT --creases {out.name}`")
    return EXIT_OK


def _cmd_animate(args) -> int:
    if args.source is not None:
        return _animate_from(args)
    for flag, value in (("--fps", args.fps), ("--smooth", args.smooth),
                        ("--start-frame", args.start_frame), ("--format", args.format)):
        if value is not None:
            raise _usage(f"{flag} goes with --from, not --preset")
    if args.mirror:
        raise _usage("--mirror goes with --from, not --preset")
    from usdhand.usd.authoring import animate_file  # lazy: start-up time

    out, n = animate_file(args.input, args.preset, args.output, args.frames, args.prim,
                          max_frames=args.max_frames)
    print(f"wrote {out}: preset {args.preset}, {n} frames of hand:pose:angles")
    return EXIT_OK


def _usage(message: str) -> Exception:
    from usdhand.errors import UsdhandError  # lazy: start-up time

    return UsdhandError(message)


def _smooth(text: str) -> tuple[float, float]:
    """``--smooth MINCUTOFF,BETA``: two numbers."""
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected MINCUTOFF,BETA, e.g. "
                                         "1.0,0.01") from None
    return a, b


def _animate_from(args) -> int:
    from usdhand.usd.trackingio import animate_from_tracking  # lazy: start-up time

    if args.frames is not None:
        raise _usage("--frames goes with --preset; a recording sets its own frames "
                     "(--start-frame N, --fps N)")
    report = animate_from_tracking(
        args.input, args.source, args.output, format=args.format, fps=args.fps,
        smooth=args.smooth, mirror=args.mirror,
        start_frame=1 if args.start_frame is None else args.start_frame,
        prim_path=args.prim, max_frames=args.max_frames)
    sol = report.solution
    print(f"wrote {report.output}: {report.frames} frames of hand:pose:angles from "
          f"{args.source} ({report.family}, {report.fps:g} fps, frames {report.start_frame}:"
          f"{report.start_frame + report.frames - 1}); {report.residual_text()}; "
          f"{sol.filled_frames} frames filled")
    return EXIT_OK


def _cmd_export_joints(args) -> int:
    from usdhand.usd.trackingio import export_joints  # lazy: start-up time

    out, fmt, n = export_joints(args.input, args.output, args.format, args.prim)
    print(f"wrote {out}: {n} frames of posed joints ({fmt})")
    return EXIT_OK


def _cmd_bake(args) -> int:
    from usdhand.diagnostics import terminal_progress  # lazy: start-up time

    stack = [s.strip() for s in args.deformers.split(",") if s.strip()] if args.deformers \
        else None
    if (len(args.input) > 1 or args.outdir or args.chunk_frames is not None or args.cluster
            or args.clips or args.flatten):
        return _farm_bake(args, stack, terminal_progress("baking"))
    from usdhand.usd.bake import bake  # lazy: start-up time

    report = bake(args.input[0], args.output, frames=args.frames, deformers=stack,
                  prim_path=args.prim, progress=terminal_progress("baking"),
                  max_frames=args.max_frames)
    kernels = "; numba kernels" if report.kernels == "numba" else ""
    print(f"wrote {report.output}: {report.frames} frames x {report.vertices} points of "
          f"{report.prim} ({', '.join(report.deformers)}{kernels})")
    return EXIT_OK


def _farm_bake(args, stack: list[str] | None, progress) -> int:
    """``usdhand bake`` in frame ranges or several inputs at once (:mod:`usdhand.farm`)."""
    from usdhand.farm.cluster import start_worker_server  # lazy: start-up time

    start_worker_server(args.cluster)  # a local cluster's workers import beside ours
    from usdhand.farm import bake  # lazy: start-up time

    reports = bake(args.input, args.output, outdir=args.outdir, chunk_frames=args.chunk_frames,
                   cluster=args.cluster, clips_dir=args.clips, flatten=args.flatten,
                   frames=args.frames, deformers=stack, prim_path=args.prim,
                   max_frames=args.max_frames, progress=progress)
    for r in reports:
        how = (f"{r.chunks} clips in {r.clips}" if r.clips is not None and not args.flatten
               else "one layer")
        kept = f", {r.kept} kept from an earlier run" if r.kept else ""
        print(f"wrote {r.output}: {r.frames} frames x {r.vertices} points of {r.prim} "
              f"({', '.join(r.deformers)}; {how}{kept})")
    return EXIT_OK


def _cmd_info(args) -> int:
    from usdhand.usd.info import rig_info  # lazy: start-up time

    info = rig_info(args.input, args.prim)
    print(info.text())
    return EXIT_OK if info.ok else EXIT_CHECK

def _cmd_quality(args) -> int:
    import json  # lazy: start-up time

    from usdhand.diagnostics import terminal_progress  # lazy: start-up time
    from usdhand.metrics import format_bones, format_table  # lazy: start-up time
    from usdhand.usd.quality import quality_file  # lazy: start-up time

    rows = quality_file(args.input, args.poses, args.deformers, args.prim,
                        progress=terminal_progress("measuring"))
    print(json.dumps([r.as_dict() for r in rows], indent=1, allow_nan=False) if args.json
          else format_bones(rows) if args.bones else format_table(rows))
    return EXIT_OK


def _cmd_render(args) -> int:
    from usdhand.diagnostics import terminal_progress  # lazy: start-up time
    from usdhand.render.job import parse_size, render_file  # lazy: start-up time

    report = render_file(args.input, args.output, frames=args.frames, turntable=args.turntable,
                         size=parse_size(args.size), fmt=args.format, sheet=args.sheet,
                         color=args.color, guides=args.guides, prim_path=args.prim,
                         progress=terminal_progress("rendering"), samples=args.samples,
                         max_frames=args.max_frames)
    print(f"wrote {len(report.images)} images to {args.output}"
          + (f" and the contact sheet {report.sheet}" if report.sheet else ""))
    return EXIT_OK


def _cmd_compare(args) -> int:
    from usdhand.render.compare import Thresholds, compare_paths  # lazy: start-up time

    given = {k: getattr(args, k) for k in ("fail", "failpercent", "hardfail", "warn")}
    th = Thresholds(**{k: v for k, v in given.items() if v is not None})
    results = compare_paths(args.a, args.b, th, diff=args.diff, scale=args.scale)
    for r in results:
        print(r.report())
    failed = [r for r in results if not r.passed]
    if len(results) > 1:
        print(f"{len(results) - len(failed)} of {len(results)} images pass")
    return EXIT_CHECK if failed else EXIT_OK


def _cmd_demo(args) -> int:
    from usdhand.demo import run_demo  # lazy: start-up time

    run_demo(Path(args.output), vertices=args.vertices)
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line, like every other error (exit 2). An option in ``waived_by``
    is required unless the option it names is given (``bake``: ``-o`` unless ``--outdir``)."""

    waived_by: dict[str, str] = {}

    def parse_known_args(self, args=None, namespace=None):
        given = list(sys.argv[1:] if args is None else args)
        for action in self._actions:
            other = self.waived_by.get(action.dest)
            if other is not None:
                action.required = not any(a == other or a.startswith(f"{other}=")
                                          for a in given)
        return super().parse_known_args(given, namespace)

    def error(self, message: str):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _at_least_one(text: str) -> int:
    """``--max-frames N``, ``--chunk-frames N``: a whole number >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text}: must be at least 1")
    return n


def _add_max_frames(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-frames", type=_at_least_one, default=MAX_FRAMES, metavar="N",
                   help=f"refuse frame ranges longer than N frames (default {MAX_FRAMES:,}), "
                   "checked before any work")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="usdhand", description="Spline-based hand rigging and deformation for USD "
        "(Lee, Yoon, Kim: Human Hand Deformation with Splines).")
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks on errors, and usd-core's own stderr as it is")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = sub.add_parser("demo", help="sample hand -> rig -> fist animation -> bake")
    p.add_argument("-o", "--output", default="usdhand-demo", help="output folder")
    p.add_argument("--vertices", type=int, default=7500, help="sample hand resolution")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("sample", help="write the embedded sample hand")
    p.add_argument("-o", "--output", required=True, help="output .usda/.usdc")
    p.add_argument("--vertices", type=int, default=7500,
                   help="approximate vertex count (1,500 to 120,000)")
    p.add_argument("--side", choices=("left", "right"), default="right")
    p.set_defaults(func=_cmd_sample)

    p = sub.add_parser("rig", help="build the spline rig of a hand mesh")
    p.add_argument("input", help="hand mesh: .usd/.usda/.usdc (UsdSkel) or .glb/.gltf")
    p.add_argument("-o", "--output", required=True, help="rigged layer (.usda/.usdc)")
    p.add_argument("--weights", choices=("funnel", "skin"), default=None,
                   help="sweep weights (default: skin when the input has skin weights)")
    p.add_argument("--joint-map", help="JSON file mapping rig joints to skeleton joints")
    p.add_argument("--prim", help="mesh prim path when the stage has several meshes")
    p.add_argument("--creases", metavar="FILE",
                   help="palm creases: a JSON crease file or a mask image painted on the "
                   "template of `usdhand creases` (default: samples/creases.json)")
    p.add_argument("--crease-depth", type=float, default=1.5, metavar="MM",
                   help="maximum depth of creases read from a mask, millimetres (default 1.5)")
    p.add_argument("--no-creases", action="store_true", help="rig without palm creases")
    p.add_argument("--joints", metavar="JOINTS.json",
                   help="rig a mesh that has no skeleton (USD, or glTF without a skin): one "
                   "frame of hand tracking "
                   "(any format `animate --from` reads) in the mesh's rest pose and space")
    p.set_defaults(func=_cmd_rig)

    p = sub.add_parser("creases", help="write the palm (u, v) template to paint creases on")
    p.add_argument("input", help="rigged USD layer")
    p.add_argument("--template", required=True, metavar="OUT.png",
                   help="image to write (PNG or EXR)")
    p.add_argument("--size", type=int, default=1024, help="template size in pixels")
    p.add_argument("--prim", help="rigged mesh prim path")
    p.set_defaults(func=_cmd_creases)

    p = sub.add_parser("animate", help="write a joint-angle animation: a preset, or a "
                       "hand-tracking recording solved onto the rig")
    p.add_argument("input", help="rigged USD layer")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--preset", choices=("open", "fist", "grasp", "point", "count", "wave"),
                      help="a preset animation over --frames")
    what.add_argument("--from", dest="source", metavar="FILE",
                      help="hand tracking: webxr-hand / openxr-hand / mediapipe-hand JSON "
                      "or CSV (docs/tracking.md)")
    p.add_argument("-o", "--output", required=True, help="animation layer (.usda/.usdc)")
    p.add_argument("--frames", help="preset frame range A:B (default 1:48, 24 fps)")
    _add_max_frames(p)
    p.add_argument("--format", choices=("webxr-hand", "openxr-hand", "mediapipe-hand", "csv"),
                   help="--from: what the file must be (default: JSON by its 'format', "
                   "else CSV)")
    p.add_argument("--fps", type=float,
                   help="--from: frames per second written (default: the stage's "
                   "timeCodesPerSecond); the recording is resampled to it")
    p.add_argument("--smooth", type=_smooth, metavar="MINCUTOFF,BETA",
                   help="--from: One Euro filter on the angles (min cutoff Hz, beta); off "
                   "by default")
    p.add_argument("--mirror", action="store_true",
                   help="--from: mirror the recording (it holds the other hand)")
    p.add_argument("--start-frame", type=int, metavar="N",
                   help="--from: time code of the first frame (default 1)")
    p.add_argument("--prim", help="rigged mesh prim path")
    p.set_defaults(func=_cmd_animate)

    p = sub.add_parser("export-joints", help="write the posed rig's joints at each pose "
                       "sample as a hand-tracking file")
    p.add_argument("input", help="posed, rigged USD layer")
    p.add_argument("-o", "--output", required=True, help="tracking file (.json/.csv)")
    p.add_argument("--format", choices=("webxr-hand", "openxr-hand", "mediapipe-hand", "csv"),
                   help="default: csv for a .csv output, else webxr-hand")
    p.add_argument("--prim", help="rigged mesh prim path")
    p.set_defaults(func=_cmd_export_joints)

    p = sub.add_parser("bake", help="bake point, normal and extent time samples")
    p.add_argument("input", nargs="+", help="posed, rigged USD layer (several with --outdir)")
    p.add_argument("-o", "--output", help="baked layer (.usdc default)")
    p.add_argument("--outdir", metavar="DIR",
                   help="instead of -o: bake every input into DIR/<name>.baked.usda (clip "
                   "sets) or .baked.usdc (plain layers)")
    p.waived_by = {"output": "--outdir"}
    p.add_argument("--frames", help="frame range A:B (default: the stage's range)")
    _add_max_frames(p)
    p.add_argument("--deformers", help="comma-separated stack (default: hand:deformers)")
    p.add_argument("--prim", help="rigged mesh prim path")
    p.add_argument("--chunk-frames", type=_at_least_one, metavar="N",
                   help="bake N frames per task, each into a value clip under OUT.clips/, "
                   "stitched into a clip set at OUT (docs/farm.md)")
    p.add_argument("--cluster", metavar="local[:WORKERS]|tcp://HOST:PORT",
                   help="run the tasks on a Dask cluster: local worker processes (default "
                   "one per CPU) or a running scheduler (needs usdhand[farm])")
    p.add_argument("--clips", metavar="DIR", help="folder of the clip layers "
                   "(default OUT.clips beside OUT)")
    p.add_argument("--flatten", action="store_true",
                   help="with --chunk-frames: write one plain layer with every sample "
                   "instead of a clip set")
    p.set_defaults(func=_cmd_bake)

    p = sub.add_parser("info", help="rig summary and validation (exit 1 on an invalid rig)")
    p.add_argument("input", help="rigged USD layer")
    p.add_argument("--prim", help="rigged mesh prim path")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("quality", help="volume, self-intersection (fold/contact), stretch "
                       "and palm figures per deformer stack and pose")
    p.add_argument("input", help="rigged USD layer (or a .glb/.gltf hand, rigged in memory)")
    p.add_argument("--poses", help="comma-separated poses: rest, open, fist, grasp, point, "
                   "random<seed> (uniform within the rig's limits; default rest,fist,grasp)")
    p.add_argument("--deformers", metavar="STACK;STACK",
                   help="stacks separated by ';', stages by ',' (default: hand:deformers, "
                   "plus lbs and dqs when registered)")
    p.add_argument("--json", action="store_true",
                   help="print the rows as JSON on stdout (every bone's volume change) "
                   "instead of the table")
    p.add_argument("--bones", action="store_true",
                   help="print every bone's volume change (a row per bone) instead of the "
                   "table")
    p.add_argument("--prim", help="rigged mesh prim path")
    p.set_defaults(func=_cmd_quality)

    p = sub.add_parser("render", help="render frames or a turntable with pyrender (headless)")
    p.add_argument("input", help="posed or baked, rigged USD layer")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--frames", help="time codes A:B, or one time T (default: all)")
    _add_max_frames(p)
    p.add_argument("--turntable", type=int, metavar="N",
                   help="N views around the up axis at one frame (the last)")
    p.add_argument("--size", default="512x512", help="image size WxH (default 512x512)")
    p.add_argument("--format", choices=("png", "exr"), default="png")
    p.add_argument("--sheet", action="store_true", help="also write a labelled contact sheet")
    p.add_argument("--color", default="skin",
                   help="skin (the material), weights (sweep weights as colours, paper "
                   "Fig. 7), palm (palm region blue, crease depth red) or volume (each "
                   "bone's volume change against rest: blue loss, red gain, full at 10%%)")
    p.add_argument("--guides", action="store_true",
                   help="draw the rig's guides (sweep curves and keys, palm surface and "
                   "points, creases) over the mesh")
    p.add_argument("--samples", type=int, default=0, metavar="N",
                   help="multisamples per pixel: 0 (default) draws one and smooths edges with "
                   "FXAA; 4 is multisampling as pyrender does it (about 1.5x slower per view "
                   "on llvmpipe)")
    p.add_argument("--prim", help="rigged mesh prim path")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("compare", help="compare images or folders of images (idiff-like)")
    p.add_argument("a", help="image or folder")
    p.add_argument("b", help="image or folder (same names)")
    p.add_argument("--fail", type=float, help="per-channel fail threshold (default 0.004)")
    p.add_argument("--failpercent", type=float,
                   help="percent of pixels allowed over --fail (default 0.02)")
    p.add_argument("--hardfail", type=float,
                   help="fail if any pixel differs by more (default: no limit)")
    p.add_argument("--warn", type=float, help="warn threshold (default 1e-6)")
    p.add_argument("--diff", help="write |A - B| x --scale here (a folder for folders)")
    p.add_argument("--scale", type=float, default=10.0, help="diff image scale (default 10)")
    p.set_defaults(func=_cmd_compare)
    return parser


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    sys.stderr.write(f"usdhand: warning: {' '.join(str(message).split())}\n")


def _interrupted(verb: str | None) -> int:
    """Exit 130, saying what was written before the signal (normally nothing)."""
    interrupt.forget_unhandled_mark()
    who = f"usdhand {verb}" if verb else "usdhand"
    done = interrupt.written()
    if not done:
        sys.stderr.write(f"{who}: interrupted; no output written\n")
    else:
        more = f" and {len(done) - 1} more" if len(done) > 1 else ""
        sys.stderr.write(f"{who}: interrupted after writing {done[-1]}{more}\n")
    return EXIT_INTERRUPTED


def _failed(args: argparse.Namespace, exc: BaseException) -> int:
    """One line for a failure: exit 2 for the user's mistakes, 3 for a bug in usdhand."""
    from usdhand.errors import is_user_error  # lazy: start-up time

    if args.debug:
        traceback.print_exc()
    msg = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, MemoryError):
        msg = f"out of memory ({msg}); the job is too big for this machine"
    if is_user_error(exc):
        sys.stderr.write(f"usdhand {args.verb}: error: {msg}\n")
        return EXIT_INPUT
    sys.stderr.write(f"usdhand {args.verb}: internal error: {type(exc).__name__}: {msg} "
                     "(a bug in usdhand; rerun with --debug for the traceback)\n")
    return EXIT_BUG


def main(argv: list[str] | None = None) -> int:
    """Run one verb; returns the exit code (0 ok, 1 a check failed, 2 the user's mistake,
    3 a bug in usdhand, 130 interrupted).

    SIGINT and SIGTERM are handled from the first instruction on (:mod:`usdhand.fileio.interrupt`:
    recorded, so a signal swallowed during a pxr import still stops the verb and no output
    is renamed into place once one has arrived)."""
    previous = args = None
    try:
        previous = interrupt.install()
        interrupt.check()
        args = build_parser().parse_args(argv)
        interrupt.check()
        with warnings.catch_warnings():
            if not args.debug:
                warnings.showwarning = _warning_line
                # numpy's floating-point warnings are not the user's business: non-finite
                # results are checked and reported where they matter
                warnings.simplefilter("ignore", RuntimeWarning)
            filtering = contextlib.nullcontext() if args.debug else filtered_stderr()
            with filtering:
                try:
                    code = args.func(args)
                    interrupt.check()
                    return code
                except KeyboardInterrupt:
                    raise
                except Exception as exc:
                    if interrupt.received() is not None:
                        raise KeyboardInterrupt from None  # a failure a signal caused
                    return _failed(args, exc)
    except KeyboardInterrupt:
        return _interrupted(getattr(args, "verb", None))
    finally:
        interrupt.restore(previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
