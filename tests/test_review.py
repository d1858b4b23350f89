"""Regression tests for defects found in review of the Blender-facing code.

Each test reproduces one defect with the real ``bpy`` module and a real scene (the
demo walk through Blender's BVH importer) and fails without its fix.
"""

from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")

from test_live import demo_rig  # noqa: E402

pytestmark = pytest.mark.usefixtures("empty_scene")


# -----------------------------------------------------------------------------
# Live preview


def test_live_toggle_cannot_be_keyframed_so_evaluation_never_starts_a_preview(ext, monkeypatch):
    """The toggle starts and stops a runtime session: an F-curve on it would make the
    animation system call start/stop on the *evaluated* scene copy at every frame."""
    from mpcm import live

    scene = bpy.context.scene
    demo_rig()
    scene.mpcm.live.enabled = True
    assert scene.mpcm.live.enabled, scene.mpcm.live.status
    with pytest.raises((TypeError, RuntimeError)):
        scene.keyframe_insert("mpcm.live.enabled", frame=1)

    calls = []
    start, stop = live.start, live.stop
    monkeypatch.setattr(live, "start", lambda sc, obj: (calls.append(sc.is_evaluated), start(sc, obj)))
    monkeypatch.setattr(live, "stop", lambda sc, message="": (calls.append(sc.is_evaluated), stop(sc, message)))
    for frame in range(1, 6):
        scene.frame_set(frame)
    assert calls == [] and scene.mpcm.live.enabled
