"""Shared test fixtures: the engine, the extension loaded as a package, real mocap."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MOCAP = Path(os.environ.get("MPCM_MOCAP", ROOT.parent / "shared" / "mocap"))
CLI_ENTRY = ROOT / "mpcm_cli.py"

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def load_extension():
    """Import the repository root as the package ``mpcm`` (as Blender would)."""
    from mpcm_cli import load_package

    return load_package()


def mocap_path(relative: str) -> Path:
    path = MOCAP / relative
    if not path.exists():
        pytest.skip(f"real mocap not available: {path} (the shared/mocap folder is absent)")
    return path


def read_mocap(relative: str, drop_tpose: bool = False):
    """A real clip as the engine's BVH reader parses it (skips when absent); ``drop_tpose``
    leaves out frame 0, cgspeed's synthetic T-pose of the CMU conversions (cmu/SOURCE.md)."""
    from mpcm_addon import read_bvh

    bvh = read_bvh(str(mocap_path(relative)))
    if drop_tpose:
        bvh.values = bvh.values[1:].copy()
    return bvh


def run_cli(*args) -> subprocess.CompletedProcess:
    """Run the batch CLI (``mpcm_cli.py``) in a fresh interpreter; arguments may be paths."""
    return subprocess.run([sys.executable, str(CLI_ENTRY), *map(str, args)], capture_output=True, text=True,
                          timeout=600)


def bvh_points(bvh):
    """World joint positions ``(T, J, 3)`` of every frame of a parsed BVH."""
    motion = bvh.motion()
    return bvh.skeleton().points(motion.quats, motion.locs)


def new_empty_scene() -> None:
    """Reset Blender to an empty factory scene, with Blender's BVH importer available."""
    import addon_utils
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not hasattr(bpy.types, "IMPORT_ANIM_OT_bvh"):
        addon_utils.enable("io_anim_bvh", default_set=False)


def save_mocap_blend(path, relative: str, name: str, **options) -> None:
    """A .blend at ``path`` holding only real mocap imported as armature ``name`` (``options``: the importer's)."""
    import bpy

    new_empty_scene()
    import_mocap(relative, **options).name = name
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=False)


def import_mocap(relative: str, **options):
    """Real mocap imported as Blender's BVH importer does for a user (scene fps updated,
    ``options`` passed on); the new armature, with its action."""
    import bpy

    options.setdefault("update_scene_fps", True)
    assert bpy.ops.import_anim.bvh(filepath=str(mocap_path(relative)), **options) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.type == 'ARMATURE' and obj.animation_data.action is not None
    return obj


def import_demo_walk(**options):
    """The demo walk (``sample_scenes.generated``), written as BVH by the engine and brought in
    with Blender's BVH importer (scene fps updated, ``options`` passed on); the new armature."""
    import bpy

    load_extension()
    from mpcm.mpcm_addon.bvh import write_bvh
    from mpcm.sample_scenes.generated import demo_bvh

    bvh, values = demo_bvh()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "DemoWalk.bvh"
        write_bvh(str(path), bvh, values)
        assert bpy.ops.import_anim.bvh(filepath=str(path), update_scene_fps=True, **options) == {'FINISHED'}
    return bpy.context.active_object


def fcurve_keys(fc):
    """An F-curve's keyframe points ``(K, 2)`` (frame, value) as Blender stores them (float32)."""
    import numpy as np

    co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
    fc.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2)


def action_keys(action, slot=None) -> dict:
    """``{(data_path, array_index): fcurve_keys}`` of ``action``'s F-curves for ``slot`` (default: its first)."""
    from bpy_extras import anim_utils

    bag = anim_utils.action_get_channelbag_for_slot(action, slot or action.slots[0])
    return {(fc.data_path, fc.array_index): fcurve_keys(fc) for fc in bag.fcurves}


def punch_box(skeleton, motion, depth: float = 0.10):
    """A box in the way of the right hand's furthest reach, entered by ``depth`` body sizes.

    Returns ``(box, world)``: the engine obstacle and the capture's world transforms.
    """
    import numpy as np

    from mpcm_addon.obstacles import MeshObstacle
    from sample_scenes.shapes import box_mesh

    size = skeleton.size()
    world = skeleton.world_transforms(motion.quats, motion.locs)
    hand = world[:, skeleton.index("rHand"), :3, 3]
    reach = hand - world[:, 0, :3, 3]
    reach[:, 1] = 0.0
    far = int(np.argmax(np.linalg.norm(reach, axis=1)))
    direction = reach[far] / np.linalg.norm(reach[far])
    half = 0.15 * size
    centre = hand[far] + direction * (half - depth * size)
    return MeshObstacle(*box_mesh(centre - half, centre + half), "box"), world


@pytest.fixture
def mocap():
    return mocap_path


@pytest.fixture
def ext():
    """The extension, registered for the duration of one test."""
    module = load_extension()
    module.register()
    try:
        yield module
    finally:
        module.unregister()


@pytest.fixture
def empty_scene():
    """An empty factory scene with Blender's BVH importer available."""
    new_empty_scene()
    yield
