"""``DatasetSpec``: a registry entry of ``geoadapt.registry.DATASETS`` with the data set's units and depth caps.

Example:
    >>> from geoadapt.registry import DATASETS
    >>> spec = DATASETS.get("simcol3d")
    >>> spec.units, spec.depth_range, spec.eval_depth_cap
    ('mm', (0.0, 200.0), 150.0)
    >>> dataset = spec.open("/data/SimCol3D", split="test", offsets=(0, 1), size=(224, 224))   # doctest: +SKIP
    >>> sequences = spec.sequences("/data/SimCol3D", split="test")                           # doctest: +SKIP
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, List, Optional, Tuple, Union

from ..registry import DATASETS
from .sequence import FrameSequence
from .snippets import SnippetDataset

__all__ = ["DatasetSpec", "register_dataset"]


@dataclass(frozen=True)
class DatasetSpec:
    """How to read one data set, and what its numbers mean.

    Attributes:
        name: registry name.
        reader: ``reader(root, split, **loader_options) -> list[FrameSequence]`` (checks the files first).
        units: length unit of depth and translations.
        depth_range: ``(min, max)`` of valid ground-truth depth, or None without depth.
        eval_depth_cap: the evaluation protocol's depth cap (pixels beyond it are ignored), or None.
        splits: the split names ``reader`` accepts (a list of sequence names is always accepted too).
        has_depth, has_poses: which ground truth it provides.
        description: one line for ``geoadapt list``.
    """

    name: str
    reader: Callable[..., List[FrameSequence]]
    units: str = "mm"
    depth_range: Optional[Tuple[float, float]] = None
    eval_depth_cap: Optional[float] = None
    splits: Tuple[str, ...] = ("all",)
    has_depth: bool = False
    has_poses: bool = False
    description: str = ""

    @property
    def depth_cap(self) -> Optional[float]:
        """The largest valid depth (the upper end of ``depth_range``)."""
        return None if self.depth_range is None else self.depth_range[1]

    def loader_options(self) -> Tuple[str, ...]:
        """Keyword options of the reader (everything else ``open`` passes to ``SnippetDataset``)."""
        parameters = inspect.signature(self.reader).parameters.values()
        return tuple(p.name for p in parameters if p.kind is inspect.Parameter.KEYWORD_ONLY)

    def sequences(self, root: Union[str, Path], split: Union[str, List[str]] = "all",
                  **options: Any) -> List[FrameSequence]:
        """The checked sequences of ``split`` (whole trajectories, e.g. for evaluation)."""
        return self.reader(Path(root), split, **options)

    def open(self, root: Union[str, Path], split: Union[str, List[str]] = "all", **options: Any) -> SnippetDataset:
        """A ``SnippetDataset`` over ``split``.

        Args:
            root: the data set's folder.
            split: a split name (``self.splits``) or a list of sequence names.
            **options: the reader's options (``self.loader_options()``, e.g. ``intrinsics=`` for SimCol3D) and
                ``SnippetDataset``'s (``offsets``, ``stride``, ``step``, ``both_orders``, ``size``,
                ``keep_aspect``, ``patch_size``, ``flip_probability``, ``relight_probability``, ``ground_truth``).
        """
        names = self.loader_options()
        loader = {k: v for k, v in options.items() if k in names}
        snippet = {k: v for k, v in options.items() if k not in names}
        valid = set(names) | set(inspect.signature(SnippetDataset).parameters) - {"sequences", "units"}
        unknown = sorted(set(snippet) - valid)
        if unknown:
            raise TypeError(f"unknown option(s) {unknown} for data set {self.name!r}; valid: {sorted(valid)}")
        return SnippetDataset(self.sequences(root, split, **loader), units=self.units, **snippet)


def register_dataset(spec: DatasetSpec) -> DatasetSpec:
    """Add ``spec`` to ``geoadapt.registry.DATASETS`` under ``spec.name``."""
    DATASETS.add(spec.name, spec)
    return spec
