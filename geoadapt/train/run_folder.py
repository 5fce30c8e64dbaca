"""A training run's output folder: one run at a time, no mixing of an old run's files into a new one.

:class:`RunFolder` locks the folder for the run's lifetime (a second ``geoadapt train`` into it is refused at
once), refuses a folder that holds another run unless the run resumes it or overwrites it, removes the
temporary files of checkpoint saves that a kill interrupted, and on resume cuts the step logs back to the
checkpoint's step so that the steps run again are not logged twice.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path
from typing import List, Optional, Union

from filelock import FileLock, Timeout

__all__ = ["RunFolder", "RunFolderError", "RUN_FILES", "STEP_LOGS"]

logger = logging.getLogger("geoadapt.train")

LOCK_NAME = ".geoadapt_train.lock"
STEP_LOGS = ("train_log.jsonl", "val_log.jsonl")
RUN_FILES = ("checkpoint.pt", *STEP_LOGS, "recipe.yaml", "run.json", "adapters.safetensors", "backbone.safetensors",
             "tb")
"""What a run writes into its folder (``tb`` is a folder); a new run that overwrites removes exactly these."""


class RunFolderError(ValueError):
    """A run folder that another run is using, or that holds a finished or interrupted run."""


class RunFolder:
    """The output folder of one training run (used by the rank-0 process only)."""

    def __init__(self, path: Union[str, Path]) -> None:
        self.path = Path(path)
        self._lock: Optional[FileLock] = None

    def claim(self, *, resume: bool, overwrite: bool) -> None:
        """Lock the folder for this run, after checking that it may take it (:meth:`check`).

        Args:
            resume: the run continues from a checkpoint: an earlier run's files stay (the logs are cut later).
            overwrite: remove an earlier run's files (:data:`RUN_FILES`) instead of refusing the folder.

        Raises:
            RunFolderError: another process holds the lock, or the folder holds a run and neither flag is set.
        """
        self._acquire()
        try:
            self._check_contents(resume, overwrite)
        except RunFolderError:
            self.release()
            raise
        held = self.held_run_files()
        if held and overwrite and not resume:
            for name in held:
                target = self.path / name
                shutil.rmtree(target) if target.is_dir() else target.unlink()
            logger.info("overwriting the run in %s (removed %s)", self.path, ", ".join(held))
        self.remove_interrupted_saves()

    def check(self, *, resume: bool, overwrite: bool) -> None:
        """Raise what :meth:`claim` would, changing nothing: to refuse a folder before a model is built."""
        self._acquire()
        try:
            self._check_contents(resume, overwrite)
        finally:
            self.release()

    def _acquire(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(self.path / LOCK_NAME))
        try:
            lock.acquire(timeout=0)
        except Timeout:
            raise RunFolderError(f"run folder {self.path} is in use by another training run (lock file "
                                 f"{self.path / LOCK_NAME} is held); wait for it to end or choose another "
                                 "--out") from None
        self._lock = lock

    def _check_contents(self, resume: bool, overwrite: bool) -> None:
        held = self.held_run_files()
        if held and not resume and not overwrite:
            raise RunFolderError(f"run folder {self.path} already holds a run ({', '.join(held)}); continue it with "
                                 f"--resume {self.path / 'checkpoint.pt'}, start it again with --overwrite, or "
                                 "choose another --out")

    def release(self) -> None:
        """Unlock the folder (idempotent)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def held_run_files(self) -> List[str]:
        """The names of :data:`RUN_FILES` present in the folder."""
        return [name for name in RUN_FILES if (self.path / name).exists()]

    def remove_interrupted_saves(self) -> List[Path]:
        """Delete the ``.<name>.*.tmp`` files that saves killed before their ``os.replace`` left behind."""
        stale = sorted(self.path.glob(".*.tmp"))
        for path in stale:
            path.unlink()
        if stale:
            logger.info("removed %d temporary file(s) of interrupted saves in %s", len(stale), self.path)
        return stale

    def cut_logs_to_step(self, step: int) -> None:
        """Drop the step-log lines after ``step`` (those of steps a resumed run will run again), atomically."""
        for name in STEP_LOGS:
            path = self.path / name
            if not path.is_file():
                continue
            lines = path.read_text().splitlines(keepends=True)
            kept = [line for line in lines if _logged_step(line) is not None and _logged_step(line) <= step]
            if len(kept) == len(lines):
                continue
            temporary = path.with_name(f".{name}.cut.tmp")
            temporary.write_text("".join(kept))
            os.replace(temporary, path)
            logger.info("%s: dropped %d line(s) after step %d, the checkpoint's", path, len(lines) - len(kept), step)


def _logged_step(line: str) -> Optional[int]:
    """The ``step`` of a log line, or None for a line a kill cut short (it is dropped)."""
    try:
        return int(json.loads(line)["step"])
    except (ValueError, KeyError, TypeError):
        return None
