"""How the modal bake feels inside Blender: time per UI tick, cancel latency, slicing overhead.

The modal operator advances a ``BakeJob`` by one slice per timer tick; between ticks
Blender redraws and handles events. The longest slice is how long the UI can freeze.
"""

from __future__ import annotations

import time

import bpy
import numpy as np

from .. import bridge
from ..mpcm_addon import BakeSettings
from ..operators.bake_job import SLICE_SECONDS, BakeJob
from ..operators.compare import assign
from ..sample_scenes.blend import new_scene


def _import(path: str) -> bpy.types.Object:
    new_scene()
    bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=True, update_scene_duration=True)
    return bpy.context.active_object


def _restore(rig: bpy.types.Object, source, slot, action) -> None:
    assign(rig.animation_data, source, slot)
    if action is not None:
        bpy.data.actions.remove(action)


def modal_figures(path: str, settings: BakeSettings) -> dict:
    """Slice timings of one sliced bake, its total against one ``bake_object`` call, and cancel latency."""
    rig = _import(path)
    source, slot = rig.animation_data.action, rig.animation_data.action_slot

    start = time.perf_counter()
    action, result = bridge.bake_object(rig, settings)
    at_once = time.perf_counter() - start
    _restore(rig, source, slot, action)

    job = BakeJob(rig, settings)
    ticks = []
    start = time.perf_counter()
    done = False
    while not done:
        t0 = time.perf_counter()
        done = job.step(SLICE_SECONDS)
        ticks.append(time.perf_counter() - t0)
    sliced = time.perf_counter() - start
    _restore(rig, source, slot, job.action)

    job = BakeJob(rig, settings)
    job.step(SLICE_SECONDS)
    job.step(SLICE_SECONDS)
    t0 = time.perf_counter()
    job.cancel()
    cancel = time.perf_counter() - t0
    ticks_ms = np.array(ticks) * 1000.0
    middle = ticks_ms[1:-1] if len(ticks_ms) > 2 else ticks_ms
    return {
        "frames": len(result.time_stamps),
        "dofs": result.dof_count,
        "at_once": at_once,
        "sliced": sliced,
        "ticks": len(ticks),
        "first_ms": float(ticks_ms[0]),
        "last_ms": float(ticks_ms[-1]),
        "median_ms": float(np.median(middle)),
        "max_middle_ms": float(middle.max()),
        "cancel_ms": cancel * 1000.0,
        "setup_ms": result.timings.get("setup", float("nan")) * 1000.0,
    }
