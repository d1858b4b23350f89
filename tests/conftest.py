"""Shared test fixtures: the engine, the extension loaded as a package, real mocap."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MOCAP = Path(os.environ.get("MPCM_MOCAP", ROOT.parent / "shared" / "mocap"))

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


@pytest.fixture
def mocap():
    return mocap_path
