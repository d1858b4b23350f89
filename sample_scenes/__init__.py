"""Deterministic builders of ready-to-bake sample scenes (not part of the built extension).

``catalog.SCENES`` names them; ``demo.run`` builds, bakes and pictures them all
(``./mpcm demo``). The motion is authored here (``authoring``), written as BVH with the
engine's writer and imported with Blender's own importer (``blend``). This module
imports nothing, so ``shapes`` stays importable without Blender.
"""
