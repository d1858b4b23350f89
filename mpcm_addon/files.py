"""Files that appear whole or not at all.

Every output of a bake (the BVH, the ``.blend``, the JSON report, a batch's list) is
written beside its place and moved in with one ``os.replace``, so a reader never sees a
half-written file and a failure, or Ctrl-C, leaves the old file (or none) and no stray.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def whole_file(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """A temporary path beside ``path`` (ending in ``suffix``, for writers that care) to
    write the file to; moved onto ``path`` when the block ends without an error, removed
    in every other case."""
    path = os.fspath(path)
    folder, name = os.path.split(path)
    tmp = os.path.join(folder, f".{name}.tmp{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):  # only when the write or the move failed
            os.remove(tmp)


def write_whole(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all."""
    with whole_file(path) as tmp, open(tmp, "wb") as handle:
        handle.write(data)
