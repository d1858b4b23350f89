"""The sample scenes by name: each module has ``NAME``, ``TITLE``, ``SETTINGS`` and ``build(path)``."""

from __future__ import annotations

from . import hand, human_walk, kick, quadruped

SCENES = {module.NAME: module for module in (human_walk, kick, quadruped, hand)}

# Each builder writes a ready-to-bake .blend to the path given and returns it.
build_human_walk = human_walk.build
build_kick = kick.build
build_quadruped = quadruped.build
build_hand = hand.build
