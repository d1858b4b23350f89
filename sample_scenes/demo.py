"""``./mpcm demo``: build every sample scene, bake it with the real operator, save and picture it."""

from __future__ import annotations

import os
import time
from pathlib import Path

from . import render
from .catalog import SCENES


class DemoError(RuntimeError):
    """A sample scene that did not bake; the message is one line."""


def bake_scene(source: Path, baked: Path, png: Path) -> dict:
    """Open ``source``, run ``bpy.ops.mpcm.bake()`` on it, save ``baked`` and render ``png``.

    The extension must be registered. Returns the bake's metrics (``action["mpcm"]``).
    """
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(source), load_ui=False)
    result = bpy.ops.mpcm.bake()
    obj = bpy.context.active_object
    action = obj.animation_data.action
    if result != {'FINISHED'} or "mpcm" not in action:
        raise DemoError(f"{source.name}: the bake did not finish")
    tmp = baked.with_name(f".{baked.stem}.tmp{os.getpid()}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=False)
    os.replace(tmp, baked)
    render.render_comparison(bpy.context.scene, png)
    return action["mpcm"]["metrics"].to_dict()


def run(out: Path, names=None, say=print) -> list[dict]:
    """Build, bake and render the scenes ``names`` (default: all) into ``out``; one dict per scene."""
    import bpy

    from .blend import ensure_registered

    out.mkdir(parents=True, exist_ok=True)
    undo = ensure_registered()
    done = []
    try:
        for name in names or SCENES:
            module = SCENES[name]
            t0 = time.perf_counter()
            source = module.build(out / f"{name}.blend")
            baked, png = out / f"{name}_baked.blend", out / f"{name}.png"
            metrics = bake_scene(source, baked, png)
            ref, res = metrics["reference"], metrics["result"]
            say(f"mpcm demo: {module.TITLE}: obstacle penetration {ref['obstacle_penetration_max']:.4f} -> "
                f"{res['obstacle_penetration_max']:.4f}, foot slide {ref['foot_slide']:.3f} -> "
                f"{res['foot_slide']:.3f} (body sizes; capture -> bake) in {time.perf_counter() - t0:.1f} s")
            say(f"mpcm demo:   source {source}\nmpcm demo:   baked  {baked}\nmpcm demo:   picture {png}")
            done.append({"name": name, "source": source, "baked": baked, "png": png, "metrics": metrics})
    finally:
        undo()
        bpy.ops.wm.read_factory_settings(use_empty=True)
    return done
