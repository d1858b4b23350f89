"""Batch command line: ``mpcm bake INPUT -o OUTPUT`` and ``mpcm demo``.

Runs three ways with the same code: ``./mpcm bake ...`` (the project's Python with the
``bpy`` module), ``blender -b --python-exit-code 1 --python mpcm_cli.py -- bake ...``,
and ``blender -c mpcm bake ...`` once the extension is enabled. A ``.bvh`` input is
baked by the engine alone and written back as a drop-in replacement; a ``.blend``
input is opened in Blender, its armatures are baked into new actions, and the file
is saved to OUTPUT. Every user error is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_USAGE = 0, 2


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one clear line instead of usage + error
        raise CliError(f"{message} (see '{self.prog} --help')")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0.0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from .mpcm_addon import MODES, SOLVERS

    parser = _Parser(prog="mpcm", description="MPCM Bake: clean motion capture with bundles and matchers.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    bake = sub.add_parser(
        "bake",
        help="bake a .bvh or .blend file",
        description=(
            "Bake INPUT into OUTPUT. A .bvh gives a .bvh with the same joints, offsets, axes, "
            "units, frame count and frame time (only motion values change); a .blend gives a "
            ".blend where every baked armature has a new '<action>.mpcm' action assigned "
            "(the source actions are kept). The input is never overwritten."
        ),
    )
    bake.add_argument("input", help="a .bvh or .blend file")
    bake.add_argument("-o", "--output", required=True, help="output file, same type as the input")
    bake.add_argument("--report", help="write settings, metrics and timings as JSON here")
    bake.add_argument("--mode", choices=MODES, default="mpcm",
                      help="mpcm (matchers + bundles, default) or baseline (bundles chase the capture)")
    bake.add_argument("--weight", type=_positive_float, default=4.0, help="bundle weight M (default 4.0)")
    bake.add_argument("--spring", type=float, default=1.0, help="spring constant k (default 1.0)")
    bake.add_argument("--damping", type=float, default=0.3, help="damping c (default 0.3)")
    bake.add_argument("--solver", choices=SOLVERS, default="exact", help="matcher solver (default exact)")
    bake.add_argument("--iterations", type=_positive_int, default=10, help="gd/cg iterations per frame (default 10)")
    bake.add_argument("--speed", type=_positive_float, default=1.0, help="capture playback speed, 0.5-2.0 (default 1.0)")
    bake.add_argument("--velocity-weight", type=float, default=1.0,
                      help="matcher weight of velocity against position error (default 1.0)")
    bake.add_argument("--armature", action="append", default=[],
                      help=".blend only: bake this armature object (repeatable; default: every armature with an action)")
    demo = sub.add_parser("demo", help="bake a generated sample and say where the result is")
    demo.add_argument("--out", default=None, help="output folder (default ./out/demo)")
    return parser


def _settings(args):
    from .mpcm_addon import BakeSettings

    return BakeSettings(
        mode=args.mode,
        solver=args.solver,
        iterations=args.iterations,
        weight=args.weight,
        spring=args.spring,
        damping=args.damping,
        speed=args.speed,
        velocity_weight=args.velocity_weight,
    )


def _check_paths(source: str, target: str) -> str:
    src, out = Path(source), Path(target)
    kind = src.suffix.lower()
    if kind not in (".bvh", ".blend"):
        raise CliError(f"input must be a .bvh or .blend file: {source}")
    if not src.is_file():
        raise CliError(f"input not found: {source}")
    if not os.access(src, os.R_OK):
        raise CliError(f"input is not readable: {source}")
    if out.suffix.lower() != kind:
        raise CliError(f"output must be a {kind} file like the input: {target}")
    if out.exists() and os.path.samefile(src, out) or src.resolve() == out.resolve():
        raise CliError("output is the input; refusing to overwrite the source")
    if not out.resolve().parent.is_dir():
        raise CliError(f"output folder does not exist: {out.parent}")
    return kind


def _metric_line(metrics: dict) -> str:
    r, b, ref = metrics["result"], metrics["baseline"], metrics["reference"]
    return (
        f"delay {r['delay_frames']:.2f} frames (baseline {b['delay_frames']:.2f}), "
        f"discontinuity {r['discontinuity']:.4g} (baseline {b['discontinuity']:.4g}, "
        f"reference {ref['discontinuity']:.4g})"
    )


def bake_bvh(args) -> dict:
    import numpy as np

    from .mpcm_addon import bake, read_bvh, write_bvh

    t0 = time.perf_counter()
    bvh = read_bvh(args.input)
    skeleton, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    t1 = time.perf_counter()
    result = bake(skeleton, motion, rot, loc, _settings(args))
    t2 = time.perf_counter()
    near = bvh.values[np.round(result.time_stamps).astype(int)]
    write_bvh(args.output, bvh, bvh.values_for(result.motion, near))
    t3 = time.perf_counter()
    timings = dict(result.timings, read=t1 - t0, bake=t2 - t1, write=t3 - t2, total=t3 - t0)
    print(f"mpcm: baked {args.input} -> {args.output}: {len(result.time_stamps)} frames, "
          f"{result.dof_count} DOFs; {_metric_line(result.metrics)}")
    for note in bvh.notes:
        print(f"mpcm: note: {note}", file=sys.stderr)
    return {
        "input": str(args.input),
        "output": str(args.output),
        "frames": len(result.time_stamps),
        "dofs": result.dof_count,
        "settings": result.settings,
        "metrics": result.metrics,
        "timings": timings,
        "notes": bvh.notes,
    }


def bake_blend(args) -> dict:
    import bpy

    from . import bridge
    from .mpcm_addon import SettingsError

    t0 = time.perf_counter()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(Path(args.input).resolve()), load_ui=False)
    except RuntimeError as exc:
        raise CliError(f"cannot open {args.input}: {str(exc).strip().splitlines()[-1]}") from None
    armatures = [o for o in bpy.data.objects if o.type == 'ARMATURE']
    if args.armature:
        missing = [n for n in args.armature if n not in bpy.data.objects]
        if missing:
            raise CliError(f"no object named {', '.join(map(repr, missing))} in {args.input}")
        armatures = [bpy.data.objects[n] for n in args.armature]
        not_arm = [o.name for o in armatures if o.type != 'ARMATURE']
        if not_arm:
            raise CliError(f"not an armature: {', '.join(map(repr, not_arm))}")
    else:
        armatures = [o for o in armatures if o.animation_data and o.animation_data.action]
    if not armatures:
        raise CliError(f"no armature with an action in {args.input}")
    baked = []
    for obj in armatures:
        try:
            action, result = bridge.bake_object(obj, _settings(args))
        except (bridge.BridgeError, SettingsError) as exc:
            raise CliError(f"{obj.name}: {exc}") from None
        print(f"mpcm: baked {obj.name!r} -> action {action.name!r}: {len(result.time_stamps)} frames, "
              f"{result.dof_count} DOFs; {_metric_line(result.metrics)}")
        baked.append({"armature": obj.name, "action": action.name, "frames": len(result.time_stamps),
                      "dofs": result.dof_count, "metrics": result.metrics, "timings": result.timings,
                      "settings": result.settings})
    out = Path(args.output).resolve()
    tmp = out.with_name(f".{out.stem}.tmp{os.getpid()}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=False)
    os.replace(tmp, out)
    print(f"mpcm: wrote {args.output}")
    return {"input": str(args.input), "output": str(args.output), "armatures": baked,
            "timings": {"total": time.perf_counter() - t0}}


def run_bake(args) -> int:
    from .mpcm_addon import BvhError, SettingsError

    kind = _check_paths(args.input, args.output)
    try:
        _settings(args).validate()
        report = bake_bvh(args) if kind == ".bvh" else bake_blend(args)
    except (BvhError, SettingsError) as exc:
        raise CliError(str(exc)) from None
    if args.report:
        with open(args.report, "w", encoding="utf-8") as handle:
            json.dump(report, handle, indent=2)
        print(f"mpcm: report written to {args.report}")
    return EXIT_OK


def run_demo(args) -> int:
    from .sample_scenes import generated

    out = Path(args.out or Path.cwd() / "out" / "demo")
    out.mkdir(parents=True, exist_ok=True)
    source = generated.write_demo_scene(out / "demo_source.blend")
    result = out / "demo_baked.blend"
    report = out / "demo_report.json"
    ns = build_parser().parse_args(["bake", str(source), "-o", str(result), "--report", str(report)])
    run_bake(ns)
    print(f"mpcm demo: source scene {source}\nmpcm demo: baked scene  {result} "
          f"(armature 'DemoRig', actions 'DemoWalk' and 'DemoWalk.mpcm')\nmpcm demo: metrics      {report}")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command == "bake":
            return run_bake(args)
        if args.command == "demo":
            return run_demo(args)
        parser.print_help()
        return EXIT_USAGE
    except CliError as exc:
        print(f"mpcm: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("mpcm: interrupted; nothing was written", file=sys.stderr)
        return 130
