"""One bake of one armature, advanced in time slices: the state both ways of running Bake MPCM share.

``MPCM_OT_bake.execute`` runs a job to the end in one call; the modal operator advances
it a slice per timer tick and can cancel it. Cancelling closes the bridge's generator
before anything was written, so the blend-file is left as it was.

Imported only when a bake runs: the bridge pulls in numpy and scipy.
"""

from __future__ import annotations

import json
import math
import time
from typing import Callable

from bpy.types import Action, Context, Object, Scene

from .. import bridge
from ..mpcm_addon import BakeResult, SettingsError
from ..properties import obstacle_collection, obstacle_objects, to_settings
from .bake import report_line, summarize

# Errors a user can fix; their message is the report.
USER_ERRORS = (bridge.BridgeError, SettingsError)


class BakeJob:
    """The bake of ``obj``'s assigned action; :meth:`step` advances it, :meth:`cancel` drops it."""

    def __init__(self, obj: Object, settings, obstacles=()) -> None:
        self.obj_name = obj.name
        self.source_name = obj.animation_data.action.name
        self.fraction = 0.0
        self.action: Action | None = None
        self.result: BakeResult | None = None
        self._gen = bridge.bake_object_iter(obj, settings, obstacles)

    @classmethod
    def from_context(cls, context: Context) -> "BakeJob":
        """A job for the active armature with the scene's MPCM settings and obstacles.

        Raises ``SettingsError`` for settings that cannot be baked.
        """
        obj = context.active_object
        settings = to_settings(context.scene.mpcm, obj)
        obstacles = obstacle_objects(obstacle_collection(context.scene), obj)
        return cls(obj, settings, obstacles)

    @property
    def running(self) -> bool:
        """Whether the job can still be stepped (neither finished, failed nor cancelled)."""
        return self._gen is not None

    @property
    def done(self) -> bool:
        return self.action is not None

    def step(self, seconds: float = math.inf, progress: Callable[[float], None] | None = None) -> bool:
        """Advance the bake for about ``seconds`` (at least one engine slice); True once finished.

        ``progress`` is called with every fraction reached. The engine's and bridge's
        errors propagate; the job is then over and nothing was written.
        """
        if self._gen is None:
            return self.done
        deadline = time.perf_counter() + seconds
        try:
            while True:
                self.fraction = next(self._gen)
                if progress is not None:
                    progress(self.fraction)
                if time.perf_counter() >= deadline:
                    return False
        except StopIteration as stop:
            self.action, self.result = stop.value
            self.fraction = 1.0
            self._gen = None
            return True
        except BaseException:
            self._gen = None  # a generator that raised is finished
            raise

    def cancel(self) -> None:
        """Stop the bake; nothing it would have written exists."""
        if self._gen is not None:
            self._gen.close()  # GeneratorExit inside the engine loop: write_action never runs
            self._gen = None

    def finish(self, scene: Scene) -> str:
        """Record the finished bake as the scene's last report; returns the one-line message."""
        summary = summarize(self.source_name, self.action.name, self.result)
        summary["message"] = report_line(summary)
        scene.mpcm.last_report = json.dumps(summary)
        return summary["message"]
