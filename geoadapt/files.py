"""Writing files atomically, and naming a full disk as such.

A run killed at any moment, or a write that fails, leaves the old file or the new one, never half of one:
:func:`atomic_target` gives a temporary path beside the file and moves it over the file once it is written
whole. Torch's, numpy's and safetensors' writers report a full disk as ``RuntimeError: [enforce fail at
inline_container.cc:672]``, ``4096 requested and 4064 written`` or a ``SafetensorError``, none naming the
file: :func:`raise_if_disk_full` turns those into ``OSError(ENOSPC)`` with the file's name.
"""

from __future__ import annotations

import errno
import os
import re
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Union

__all__ = ["raise_if_disk_full", "naming_full_disk", "atomic_target", "write_text_atomic"]

PathLike = Union[str, os.PathLike]

_SHORT_WRITE = re.compile(r"\d+ requested and \d+ written")  # numpy's tofile / save on a full disk


def raise_if_disk_full(error: BaseException, path: PathLike) -> None:
    """Raise ``OSError(ENOSPC, "no space left on device while writing PATH")`` from ``error`` when that is what
    it means; return otherwise (the caller re-raises ``error``)."""
    text = str(error)
    full = (isinstance(error, OSError) and error.errno == errno.ENOSPC) or bool(_SHORT_WRITE.search(text)) or (
        isinstance(error, RuntimeError) and ("inline_container" in text or "file write failed" in text)) or (
        "No space left on device" in text)  # safetensors' SafetensorError wraps the OS error's words
    if full:
        raise OSError(errno.ENOSPC, f"no space left on device while writing {path}; what was written before "
                                    "is kept") from error


@contextmanager
def naming_full_disk(path: PathLike) -> Iterator[None]:
    """Run the block; a full disk inside it becomes :func:`raise_if_disk_full`'s error naming ``path``."""
    try:
        yield
    except Exception as error:
        raise_if_disk_full(error, path)
        raise


@contextmanager
def atomic_target(path: PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; on success it is synced and moved over ``path``.

    The temporary file is in the same folder (``os.replace`` is atomic only within one file system) and is removed
    when the writing fails; a full disk while writing is :func:`raise_if_disk_full`'s error naming ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(handle)
    try:
        with naming_full_disk(path):
            yield Path(temporary)
            handle = os.open(temporary, os.O_RDONLY)
            try:
                os.fsync(handle)
            finally:
                os.close(handle)
        os.replace(temporary, path)
    except BaseException:
        if os.path.lexists(temporary):
            os.unlink(temporary)
        raise


def write_text_atomic(path: PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through :func:`atomic_target`: ``path`` is the old file or the whole new one,
    never empty or cut short."""
    path = Path(path)
    with atomic_target(path) as temporary, open(temporary, "w") as stream:
        stream.write(text)
    return path
