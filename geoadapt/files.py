"""Writing files atomically: a run killed at any moment leaves the old file or the new one, never half of one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator, Union

__all__ = ["atomic_target"]


@contextlib.contextmanager
def atomic_target(path: Union[str, os.PathLike]) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on success it is synced and moved over ``path``.

    The temporary file is in the same folder (``os.replace`` is atomic only within one file system) and is removed
    when the writing fails.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(handle)
    try:
        yield Path(temporary)
        with open(temporary, "rb+") as stream:
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
