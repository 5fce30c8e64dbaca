"""What an evaluation runs and how, as one checked record: ``geoadapt eval`` builds it from its options, Python
passes it (or its fields) to :func:`geoadapt.eval.evaluate`.

Example:
    >>> from geoadapt.eval import EvalSettings
    >>> EvalSettings(image_size=(224, 224), protocols=["depth"], max_depth=150.0).protocols
    ('depth',)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

from ..checks import check_choice, check_in_range
from ..predict import FRAMING_MODES, POSE_METHODS, TRAJECTORY_METHODS
from ..registry import PROTOCOLS, UnknownNameError

__all__ = ["EvalSettings", "DEFAULT_CLIP_METHODS", "settings_with"]

DEFAULT_CLIP_METHODS = ("chain", "global")
"""The pose clips' trajectory methods unless told otherwise (``multiview`` needs a backbone with poses)."""


def _check_whole(value: Any, name: str, low: int) -> None:
    """A whole number (not a bool) of at least ``low``; the error names the field."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    check_in_range(value, name, low=low)


@dataclass
class EvalSettings:
    """The settings of one evaluation; every field is checked on construction and an error names the field.

    Attributes:
        image_size: ``(h, w)`` the frames are brought to (``framing_mode`` crop or pad; never squashed).
        protocols: registered protocol names (:data:`geoadapt.registry.PROTOCOLS`), or ``"all"`` for every one.
        max_depth: the depth cap in the data set's units (None: no cap).
        batch_size: pairs per forward pass; num_workers: of the streaming DataLoader.
        framing_mode: ``"crop"`` or ``"pad"``.
        pose_method: one of :data:`geoadapt.predict.POSE_METHODS` (docs/evaluation.md).
        clip_frames: frames per pose clip (0: no clips); clip_stride: frame step inside a clip.
        clip_methods: trajectory methods of the clips (:data:`geoadapt.predict.TRAJECTORY_METHODS`).
        seed: of the clip sampling (sequence i uses ``seed + i``).
        align_options: keyword arguments of :func:`geoadapt.recon.global_align` for the ``global`` clips.
        progress: show a progress bar.
    """

    image_size: Tuple[int, int]
    protocols: Union[str, Sequence[str]] = "all"
    max_depth: Optional[float] = None
    batch_size: int = 4
    num_workers: int = 0
    framing_mode: str = "crop"
    pose_method: str = "procrustes"
    clip_frames: int = 10
    clip_stride: int = 1
    clip_methods: Sequence[str] = DEFAULT_CLIP_METHODS
    seed: int = 0
    align_options: Dict[str, Any] = field(default_factory=dict)
    progress: bool = True

    def __post_init__(self) -> None:
        size = tuple(self.image_size) if isinstance(self.image_size, (list, tuple)) else ()
        if len(size) != 2 or any(isinstance(s, bool) or not isinstance(s, int) or s <= 0 for s in size):
            raise ValueError(f"image_size must be (h, w), two positive whole numbers, got {self.image_size!r}")
        self.image_size = size
        self.protocols = self._protocol_names(self.protocols)
        if self.max_depth is not None:
            check_in_range(self.max_depth, "max_depth", low=0, low_inclusive=False)
        for name, low in (("batch_size", 1), ("num_workers", 0), ("clip_frames", 0), ("clip_stride", 1)):
            _check_whole(getattr(self, name), name, low)
        _check_whole(self.seed, "seed", -2 ** 63)
        check_choice(self.framing_mode, "framing_mode", FRAMING_MODES)
        check_choice(self.pose_method, "pose_method", POSE_METHODS)
        self.clip_methods = (self.clip_methods,) if isinstance(self.clip_methods, str) else tuple(self.clip_methods)
        for method in self.clip_methods:
            check_choice(method, "clip_methods", tuple(TRAJECTORY_METHODS))
        if not isinstance(self.align_options, Mapping):
            raise ValueError(f"align_options must be a mapping of global_align options, got {self.align_options!r}")
        self.align_options = dict(self.align_options)

    @staticmethod
    def _protocol_names(protocols: Union[str, Sequence[str]]) -> Tuple[str, ...]:
        names = (protocols,) if isinstance(protocols, str) else tuple(protocols)
        if names == ("all",):
            return tuple(PROTOCOLS.names())
        if not names:
            raise ValueError(f"protocols must name at least one protocol ({', '.join(PROTOCOLS.names())}) or 'all'")
        for name in names:
            try:
                PROTOCOLS.get(name)
            except UnknownNameError as error:
                raise UnknownNameError(f"protocols: {error}") from None
        return names


def settings_with(settings: Optional[EvalSettings], fields: Mapping[str, Any]) -> EvalSettings:
    """``settings`` with ``fields`` replaced, or new settings from ``fields`` alone; an unknown field is an error
    that names it and the known ones."""
    known = [f.name for f in dataclasses.fields(EvalSettings)]
    unknown = sorted(set(fields) - set(known))
    if unknown:
        raise TypeError(f"unknown evaluation setting(s) {', '.join(unknown)}; EvalSettings has {', '.join(known)}")
    if settings is None:
        return EvalSettings(**fields)
    return dataclasses.replace(settings, **fields)
