"""A million-frame ``--extend`` in bounded memory: peak RSS and seconds of streamed bakes.

Each size is a command-line bake of ``--extend N`` in a fresh process (``long_take.child_bake``:
the child's peak resident memory from the kernel's accounting). ``MPCM_STREAM_FRAMES=0``
makes every size stream, so the sizes compare one code path; "bounded" is the peak at the
largest size within 1.25x of the peak at the smallest.
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.long_take import child_bake

BOUND = 1.25  # the largest size's peak may be this many times the smallest's


def run(mocap: Path, work: Path, clip: str = "cmu/12_01_walk.bvh",
        sizes: tuple[int, ...] = (100_000, 300_000, 1_000_000)) -> list[dict]:
    """Bake ``--extend`` of each size (streamed); prints and returns the rows."""
    source = mocap / clip
    print(f"\n== Streamed --extend of {clip} (default settings, ground auto), one process each ==")
    if not source.exists():
        print(f"skipped ({source} absent)")
        return []
    work.mkdir(parents=True, exist_ok=True)
    print(f"{'frames':>9} | {'total s':>8} | {'ms/frame':>8} | {'windows':>7} | {'peak RSS MB':>11}")
    rows = []
    for frames in sizes:
        out, report = work / f"extend_{frames}.bvh", work / f"extend_{frames}.json"
        row = child_bake(["bake", str(source), "-o", str(out), "--extend", str(frames), "--report", str(report),
                          "--quiet"], env={"MPCM_STREAM_FRAMES": "0"})
        if row["rc"] != 0:
            print(f"{frames:9d} | failed: {row['stderr'].strip().splitlines()[-1:]}")
            continue
        streamed = json.loads(report.read_text())["bakes"][0]["motion_graph"]["streamed"]
        row.update(frames=frames, windows=streamed["windows"])
        rows.append(row)
        print(f"{frames:9d} | {row['seconds']:8.1f} | {1000 * row['seconds'] / frames:8.3f} | "
              f"{row['windows']:7d} | {row['peak_mb']:11.0f}")
        for path in (out, report):
            path.unlink(missing_ok=True)
    if len(rows) >= 2:
        small, big = rows[0], rows[-1]
        ratio = big["peak_mb"] / small["peak_mb"]
        print(f"  bounded: peak at {big['frames']:,} frames is {ratio:.2f}x that at {small['frames']:,}; "
              f"target <= {BOUND}x: {'PASS' if ratio <= BOUND else 'FAIL'}")
    return rows
