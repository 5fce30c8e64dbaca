"""Exporting an adapted model to where the user's other tools are: the family's official checkpoint format.

LoRA is merged into the base weights (``geoadapt.merge_adapters``), the trained base weights are already in them,
and the result is written under the backbone's own key names, so the official loader (and
``geoadapt.create_backbone(family, pretrained=FILE)``) reads it:

- ``dust3r-pth``: an official DUSt3R ``.pth``, ``{'args': Namespace(model="AsymmetricCroCo3DStereo(...)"),
  'model': state_dict}``;
- ``vggt``: the official VGGT state dict (``model.pt``, or ``model.safetensors`` by the file's suffix);
- ``safetensors``: the geoadapt format, any family: the state dict with a metadata record of the backbone
  (preset, config) and of the adapters left after merging.

A feature injector (the DRM) has no place in the official architectures: a model carrying one is written in the
geoadapt format instead (a warning says so), which :func:`load_exported` reads back.
"""

from __future__ import annotations

import copy
import json
import logging
import warnings
from pathlib import Path
from typing import Optional, Tuple, Union

from .backbone_base import GeometryBackbone
from .files import atomic_target
from .registry import EXPORTERS

__all__ = ["export_model", "export_run", "load_exported", "EXPORT_FORMATS", "GEOADAPT_FORMAT"]

logger = logging.getLogger(__name__)

GEOADAPT_FORMAT = "safetensors"
EXPORT_FORMATS = ("dust3r-pth", "vggt", GEOADAPT_FORMAT)
"""The formats of ``geoadapt export --format``; the official ones are registered in ``EXPORTERS``."""


def _write_geoadapt(model: GeometryBackbone, path: Path) -> None:
    from safetensors.torch import save_file

    from .plugins.adapter_io import METADATA_KEY, adapters_record
    from .weights import unshared_tensors

    record = adapters_record(model)
    tensors = unshared_tensors({key.replace(".base_layer.", "."): value for key, value in model.state_dict().items()})
    with atomic_target(path) as temporary:
        save_file(tensors, str(temporary), metadata={METADATA_KEY: json.dumps(record)})


def _official_writer(model: GeometryBackbone, format: str, path: Path) -> Tuple[Optional[object], Path]:
    """The registered writer of ``format`` and the path, or ``(None, path.safetensors)`` when a DRM is attached."""
    writer = EXPORTERS.get(format)
    if writer.family != model.family:
        raise ValueError(f"export format {format!r} is the official {writer.family} checkpoint, but the model is a "
                         f"{model.family} backbone; use --format {GEOADAPT_FORMAT} or the {model.family} format")
    if model.injectors():
        names = ", ".join(type(injector).__name__ for injector in model.injectors())
        fallback = path.with_suffix(".safetensors")
        warnings.warn(f"the official {writer.family} architecture cannot hold the {names} attached to this model: "
                      f"writing the geoadapt format ({GEOADAPT_FORMAT}) to {fallback} instead of {path} "
                      "(read it with geoadapt.export.load_exported)", stacklevel=3)
        return None, fallback
    return writer, path


def export_model(model: GeometryBackbone, path: Union[str, Path], format: str = GEOADAPT_FORMAT) -> Path:
    """Write ``model`` (adapters merged, on a copy) as ``format`` (module docstring); returns the path written.

    Raises:
        ValueError: an unknown format, or an official format of another family.
    """
    from .adapters import base_state_dict
    from .plugins.adapter_io import merge_adapters

    if format not in EXPORT_FORMATS:
        raise ValueError(f"unknown export format {format!r}; choose one of {', '.join(EXPORT_FORMATS)}")
    path = Path(path)
    merged = merge_adapters(copy.deepcopy(model)).cpu()
    writer = None
    if format != GEOADAPT_FORMAT:
        writer, path = _official_writer(merged, format, path)
    if writer is None:
        _write_geoadapt(merged, path)
    else:
        writer(merged, base_state_dict(merged), path)
    logger.info("exported %s (%s) to %s", merged.preset, format if writer is not None else GEOADAPT_FORMAT, path)
    return path


def export_run(run: Union[str, Path], path: Union[str, Path], format: str = GEOADAPT_FORMAT) -> Path:
    """Export the model a training run folder holds (:func:`geoadapt.load_run`); returns the path written."""
    from .run import load_run

    return export_model(load_run(run), path, format)


def load_exported(path: Union[str, Path]) -> GeometryBackbone:
    """A model written in the geoadapt format, with the adapters it carries (the DRM), in eval mode."""
    from .factory import create_backbone
    from .plugins.adapter_io import read_adapter_file, reattach
    from .weights import load_strict

    tensors, record = read_adapter_file(path)
    backbone = record["backbone"]
    model = create_backbone(backbone["preset"], **backbone["config"])
    reattach(model, record["adapters"])
    load_strict(model, tensors, source=str(path))
    return model.eval()
