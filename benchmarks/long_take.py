"""Long takes through the command line: time per frame and peak memory of a default bake.

A long take is a shared clip played forward and back (a ping-pong, so no seam is a
jump) until it holds the frames asked for, written as a BVH with the clip's own
header. Each bake runs ``mpcm_cli.py bake`` in a fresh process, exactly as a user runs
it, and the child's peak resident memory is read from the kernel's accounting.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def write_long_take(source: Path, frames: int, path: Path) -> None:
    """A BVH of ``frames`` rows: ``source``'s motion rows forward, backward, forward, ..."""
    raw = source.read_bytes()
    head, _, body = raw.partition(b"MOTION")
    lines = [line for line in body.splitlines() if line.strip()]
    rows = [line for line in lines if not line.lstrip().lower().startswith((b"frames", b"frame time"))]
    frame_time = next(line for line in lines if line.lstrip().lower().startswith(b"frame time"))
    cycle = rows + rows[-2:0:-1]  # forward, then back without repeating either end
    with open(path, "wb") as out:
        out.write(head + b"MOTION\nFrames: %d\n" % frames + frame_time.strip() + b"\n")
        for start in range(0, frames, len(cycle)):
            out.write(b"\n".join(cycle[: frames - start]) + b"\n")


def child_bake(args: list[str]) -> dict:
    """Run one command-line bake in a fresh process; its exit code, seconds and peak RSS (MB)."""
    cli = str(ROOT / "mpcm_cli.py")
    code = f"""
import resource, runpy, sys, time
sys.argv = [{cli!r}] + sys.argv[1:]
start, rc = time.perf_counter(), 0
try:
    runpy.run_path({cli!r}, run_name="__main__")
except SystemExit as exc:
    rc = exc.code or 0
print("MPCM_CHILD", time.perf_counter() - start, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, rc)
"""
    out = subprocess.run([sys.executable, "-c", code] + args, capture_output=True, text=True)
    line = next((line for line in out.stdout.splitlines() if line.startswith("MPCM_CHILD")), None)
    if line is None:
        raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "the bake printed nothing")
    _, seconds, peak_kb, rc = line.split()
    return {"seconds": float(seconds), "peak_mb": float(peak_kb) / 1024.0, "rc": int(rc), "stderr": out.stderr}


def run(mocap: Path, work: Path, clip: str = "cmu/01_01_forward_jumps.bvh",
        sizes: tuple[int, ...] = (9_900, 99_000)) -> list[dict]:
    """Bake a long take of each size with the default settings; prints and returns the rows."""
    source = mocap / clip
    print(f"\n== Long takes: default CLI bake (ground auto) of {clip} played forward and back, one process each ==")
    if not source.exists():
        print(f"skipped ({source} absent)")
        return []
    work.mkdir(parents=True, exist_ok=True)
    print(f"{'frames':>8} | {'total s':>8} | {'ms/frame':>8} | {'loop ms/frame':>13} | {'metrics s':>9} | "
          f"{'peak RSS MB':>11}")
    rows = []
    for frames in sizes:
        take, out, report = work / f"long_{frames}.bvh", work / f"long_{frames}_baked.bvh", work / f"long_{frames}.json"
        write_long_take(source, frames, take)
        row = child_bake(["bake", str(take), "-o", str(out), "--report", str(report), "--quiet"])
        if row["rc"] != 0:
            print(f"{frames:8d} | failed: {row['stderr'].strip().splitlines()[-1:]}")
            continue
        timings = json.loads(report.read_text())["bakes"][0]["timings"]
        row.update(frames=frames, timings=timings)
        rows.append(row)
        print(f"{frames:8d} | {row['seconds']:8.2f} | {1000 * row['seconds'] / frames:8.3f} | "
              f"{timings['per_frame_ms']:13.3f} | {timings['metrics']:9.2f} | {row['peak_mb']:11.0f}")
        for path in (take, out, report):
            path.unlink(missing_ok=True)
    if len(rows) == 2:
        small, big = rows
        ratio = (big["seconds"] / big["frames"]) / (small["seconds"] / small["frames"])
        print(f"  time per frame at {big['frames']:,} frames is {ratio:.2f}x that at {small['frames']:,}; "
              f"target <= 1.25x: {'PASS' if ratio <= 1.25 else 'FAIL'}")
        print(f"  peak memory at {big['frames']:,} frames {big['peak_mb']:.0f} MB; target <= 1024 MB (1 GiB): "
              f"{'PASS' if big['peak_mb'] <= 1024 else 'FAIL'}")
    return rows
