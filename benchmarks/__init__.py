"""Benchmarks (not part of the built extension)."""
