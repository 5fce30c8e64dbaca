"""The model that ``geoadapt eval`` and ``geoadapt infer`` run, and the input size it was trained at.

The model itself comes from :mod:`geoadapt.recipe` (:func:`~geoadapt.recipe.build_model`, as in training, or its
recipe-free half :func:`~geoadapt.recipe.build_backbone` for a preset with weights); this module only picks the
source, the device and the input size.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple, Union

import torch

from ..backbone_base import GeometryBackbone
from ..checks import check_multiple_of
from ..data.transforms import fitted_size
from ..model_state import model_state

__all__ = ["LoadedModel", "load_model", "pick_device"]

logger = logging.getLogger("geoadapt.eval")

DEFAULT_SIZE = 224
"""Input size without a recipe or ``image_size``: ColonAdapter runs DUSt3R 512 / DPT at 224 x 224. The bundled
weights are the exception: they run at the size they were trained at, their preset's ``img_size``."""


@dataclass
class LoadedModel:
    """A backbone ready to run, and what it was built from.

    The input size is the one the model was trained at: :meth:`input_size` gives it for frames of a given size.

    Attributes:
        model: the backbone in eval mode on ``device``.
        device: where it runs.
        image_size: the fixed ``(h, w)`` its inputs are brought to (``image_size`` of :func:`load_model`, a
            recipe's ``data.size: [h, w]``, or 224 x 224, the paper's input size, without a recipe), or None when
            it follows the frames (a recipe's integer or absent ``data.size``).
        description: a one-line account of the weights (for reports).
        recipe: the recipe it was built from, if any.
        long_side: a recipe's integer ``data.size``: as in training (``geoadapt.data.fit_snippet``), the longer
            side of the frames becomes ``long_side``, the aspect is kept, and both sides are floored to multiples
            of ``patch_size``. None with ``image_size`` None: the recipe has no ``data.size``, so the frames keep
            their own size, floored to multiples of ``patch_size``.
        patch_size: that multiple: the recipe's ``data.patch_size``, else the model's patch size.
    """

    model: GeometryBackbone
    device: torch.device
    image_size: Optional[Tuple[int, int]]
    description: str
    recipe: Optional[object] = None
    long_side: Optional[int] = None
    patch_size: Optional[int] = None

    def __post_init__(self) -> None:
        if self.image_size is not None and self.long_side is not None:
            raise ValueError(f"give at most one of image_size (a fixed (h, w)) and long_side (an input size that "
                             f"follows the frames); got image_size={self.image_size!r}, long_side={self.long_side!r}")

    def input_size(self, frame_size: Tuple[int, int]) -> Tuple[int, int]:
        """The model input ``(h, w)`` for frames of ``frame_size = (H, W)``: ``image_size`` when fixed, else the
        size training brought such frames to (:func:`geoadapt.data.fitted_size` with ``long_side``).

        Raises:
            ValueError: the frames are too small for one patch, or the size is no multiple of the model's patch.
        """
        if self.image_size is not None:
            return self.image_size
        size = fitted_size(frame_size, self.long_side, patch_size=self.patch_size or self.model.patch_size)
        _check_patch_multiple(size, self.model.patch_size)
        return size


def pick_device(device: Optional[Union[str, torch.device]] = None) -> torch.device:
    """``device`` if given, else CUDA when available, else the CPU."""
    if device is not None:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _check_patch_multiple(size: Tuple[int, int], patch_size: int) -> None:
    check_multiple_of(size[0], patch_size, "image height")
    check_multiple_of(size[1], patch_size, "image width")


def _size_pair(value: object, place: str) -> Tuple[int, int]:
    if isinstance(value, int):
        return value, value
    if isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(v, int) for v in value):
        return int(value[0]), int(value[1])
    raise ValueError(f"{place} must be an integer or [height, width], got {value!r}")


def _build(recipe, run, backbone, pretrained, adapters):
    """``(model, recipe config, weights text)`` from exactly one of a run folder, a recipe and a preset."""
    from ..recipe import BackboneConfig, build_backbone, build_model, load_recipe
    from ..run import load_run

    if sum(source is not None for source in (recipe, run, backbone)) != 1:
        raise ValueError("give exactly one of run (a training run folder), recipe (a recipe name or YAML file) and "
                         f"backbone (a preset name, with pretrained weights); got run={run!r}, recipe={recipe!r}, "
                         f"backbone={backbone!r}")
    if run is not None:
        if pretrained is not None or adapters is not None:
            raise ValueError(f"run {run} names its own weights and adapters: drop pretrained / adapters")
        model = load_run(run)
        return model, model_state(model).recipe, None
    if recipe is not None:
        recipe_config = load_recipe(recipe)
        model = build_model(recipe_config, pretrained=pretrained, adapter_file=adapters)
        return model, recipe_config, pretrained or recipe_config.backbone.pretrained
    model = build_backbone(BackboneConfig(name=backbone, pretrained=pretrained), adapter_file=adapters)
    return model, None, pretrained


def _input_size(model, recipe_config, image_size, pretrained):
    """``(image_size, long_side, patch_size)`` of :class:`LoadedModel` (see there)."""
    data_options = recipe_config.data.options if recipe_config is not None else {}
    recipe_size = data_options.get("size")
    if image_size is not None:
        return _size_pair(image_size, "image_size"), None, None
    if recipe_config is None and pretrained == "bundled":
        return _size_pair(tuple(model.config["img_size"]), f"{model.preset} img_size"), None, None
    if recipe_config is None:
        return (DEFAULT_SIZE, DEFAULT_SIZE), None, None
    if recipe_size is None or isinstance(recipe_size, int):
        # Training read an int as the longer side and no size as the frames' own (fit_snippet): the input size
        # depends on the frames.
        return None, recipe_size, data_options.get("patch_size")
    return _size_pair(recipe_size, "recipe data.size"), None, None


def load_model(*, recipe: Optional[Union[str, Path]] = None, backbone: Optional[str] = None,
               run: Optional[Union[str, Path]] = None, pretrained: Optional[str] = None,
               adapters: Optional[Union[str, Path]] = None, device: Optional[Union[str, torch.device]] = None,
               image_size: Optional[Union[int, Tuple[int, int]]] = None) -> LoadedModel:
    """Build a backbone for evaluation or inference.

    Exactly one of ``run``, ``recipe`` and ``backbone`` is given. A run folder gives exactly the model that
    trained (:func:`geoadapt.load_run`). A recipe supplies the backbone (name, weights, config) and, without an
    adapter file, its adapters freshly attached (their initialisation is the identity, so this equals the base
    model). Both go through :func:`geoadapt.recipe.build_model`, as training does. A preset goes through its
    recipe-free half, :func:`geoadapt.recipe.build_backbone`, with the adapter file's own adapters re-attached
    (the same rules: base weights, then adapters, then the base frozen).

    Args:
        recipe: a shipped recipe name or a YAML file (``geoadapt.load_recipe``).
        backbone: a registered preset (``geoadapt list backbones``).
        run: a finished training run's folder (its ``run.json``, recipe, weights and adapters).
        pretrained: weights for ``backbone`` (overrides the recipe's ``backbone.pretrained``). Without any,
            the backbone is randomly initialised and a warning says so.
        adapters: an adapter file written by ``geoadapt.save_adapters`` / the trainer; its backbone record must
            match the model (checked before any work starts).
        device: where to run (default: CUDA when available).
        image_size: model input size, overriding the recipe's: ``(h, w)``, or an int for a square.

    Raises:
        ValueError: not exactly one of ``run``, ``recipe`` and ``backbone``; a bad ``image_size``.
        geoadapt.weights.CheckpointError: unreadable weights, an adapter file for another backbone, or an
            incomplete run folder.
    """
    model, recipe_config, weights = _build(recipe, run, backbone, pretrained, adapters)
    if weights is None and run is None:
        warnings.warn(f"no pretrained weights for backbone {model.preset!r}: running a randomly initialised model "
                      "(fine for smoke tests, meaningless numbers)", stacklevel=2)
    size, long_side, patch_size = _input_size(model, recipe_config, image_size, weights)
    if size is not None:
        _check_patch_multiple(size, model.patch_size)
    target = pick_device(device)
    model = model.to(target).eval()
    size_text = (f"{size[0]}x{size[1]}" if size is not None else f"longer side {long_side} (the frames' aspect)"
                 if long_side is not None else "the frames' own size")
    description = model_state(model).description
    logger.info("model: %s on %s at %s", description, target, size_text)
    return LoadedModel(model=model, device=target, image_size=size, description=description,
                       recipe=recipe_config, long_side=long_side, patch_size=patch_size)
