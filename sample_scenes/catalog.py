"""The sample scenes by name: each module has ``NAME``, ``TITLE``, ``SETTINGS`` and ``build(path)``."""

from __future__ import annotations

from . import hand, human_walk, kick, quadruped

SCENES = {module.NAME: module for module in (human_walk, kick, quadruped, hand)}
