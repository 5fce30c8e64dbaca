"""Writing result files so that a failure never leaves half of one, and a full disk is named as such.

Torch's and numpy's writers report a full disk as ``RuntimeError: [enforce fail at inline_container.cc:672]``
or ``4096 requested and 4064 written``, naming neither the cause nor the file: :func:`raise_if_disk_full` turns
those into ``OSError(ENOSPC)`` with the file's name.
"""

from __future__ import annotations

import errno
import os
import re
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Union

__all__ = ["raise_if_disk_full", "naming_full_disk", "write_text_atomic"]

PathLike = Union[str, os.PathLike]

_SHORT_WRITE = re.compile(r"\d+ requested and \d+ written")  # numpy's tofile / save on a full disk


def raise_if_disk_full(error: BaseException, path: PathLike) -> None:
    """Raise ``OSError(ENOSPC, "no space left on device while writing PATH")`` from ``error`` when that is what
    it means; return otherwise (the caller re-raises ``error``)."""
    text = str(error)
    full = (isinstance(error, OSError) and error.errno == errno.ENOSPC) or bool(_SHORT_WRITE.search(text)) or (
        isinstance(error, RuntimeError) and ("inline_container" in text or "file write failed" in text))
    if full:
        raise OSError(errno.ENOSPC, f"no space left on device while writing {path}; what was written before "
                                    "is kept") from error


@contextmanager
def naming_full_disk(path: PathLike) -> Iterator[None]:
    """Run the block; a full disk inside it becomes :func:`raise_if_disk_full`'s error naming ``path``."""
    try:
        yield
    except (OSError, RuntimeError) as error:
        raise_if_disk_full(error, path)
        raise


def write_text_atomic(path: PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through ``.<name>.tmp`` and a rename: ``path`` is the old file or the whole
    new one, never empty or cut short (the temporary file is removed when writing fails)."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.tmp")
    try:
        with naming_full_disk(path), open(temporary, "w") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path
