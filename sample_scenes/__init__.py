"""Deterministic builders of ready-to-bake sample scenes (not part of the built extension)."""
