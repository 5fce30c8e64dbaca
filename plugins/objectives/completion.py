"""``CrossViewCompletion``: CroCo's pretext task as an objective, the stage before DUSt3R's supervised regression.

The loss and the masking are in :mod:`geoadapt.plugins.losses.completion`; this objective owns the pixel head that
predicts the hidden patches (thrown away after pretraining, as CroCo's is).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

import torch
from torch import nn

from geoadapt.checks import check_images, check_in_range
from geoadapt.plugins.losses.common import Terms
from geoadapt.plugins.losses.completion import completion_loss, hide_patches, random_patch_mask
from geoadapt.registry import OBJECTIVES

from .base import Objective, config_or_fields

__all__ = ["CompletionConfig", "CrossViewCompletion"]


@dataclass
class CompletionConfig:
    """Attributes:
        mask_ratio: share of the first view's patches hidden (CroCo: 0.9).
        decoder_dim: width of the model's decoder tokens (``dec_embed_dim``); checked against the model.
        patch_size: the model's patch size; checked against the model.
        normalise_targets: targets normalised per patch to zero mean and unit variance (CroCo's ``norm_pix_loss``).
    """

    mask_ratio: float = 0.9
    decoder_dim: int = 128
    patch_size: int = 16
    normalise_targets: bool = True

    def __post_init__(self) -> None:
        check_in_range(self.mask_ratio, "CompletionConfig.mask_ratio", 0.0, 1.0)
        check_in_range(self.decoder_dim, "CompletionConfig.decoder_dim", 1)
        check_in_range(self.patch_size, "CompletionConfig.patch_size", 1)


@OBJECTIVES.register("cross_view_completion")
class CrossViewCompletion(Objective):
    """CroCo pretraining on pairs: hide most patches of view 1, predict their pixels from the decoder's view-1 tokens.

    The batch needs ``images [B, 2, 3, H, W]`` (any pair data set, no ground truth). The model must have
    ``decode_pair`` (the DUSt3R pair backbones). The pixel head belongs to this objective, not to the model: it is
    thrown away after pretraining, as CroCo's is. One phase, ``"main"``: the model's trainable parameters and the head.
    """

    phases = ("main",)

    def __init__(self, config: Optional[CompletionConfig] = None, **options: Any) -> None:
        super().__init__()
        self.config = config_or_fields(CompletionConfig, config, options)
        self.pixel_head = nn.Linear(self.config.decoder_dim, self.config.patch_size ** 2 * 3)

    def _check_model(self, model: nn.Module) -> None:
        if not callable(getattr(model, "decode_pair", None)):
            raise TypeError(f"cross_view_completion needs a pair backbone with decode_pair() (DUSt3R); "
                            f"got {type(model).__name__}")
        if model.patch_size != self.config.patch_size:
            raise ValueError(f"objective.patch_size is {self.config.patch_size} but the model's patch size is "
                             f"{model.patch_size}")

    def forward(self, batch: Dict[str, Any], model: nn.Module, phase: str = "main") -> Tuple[torch.Tensor, Terms]:
        self.check_phase(phase)
        if "images" not in batch:
            raise KeyError(f"cross-view completion needs batch['images']; the batch has {', '.join(sorted(batch))}")
        images = batch["images"]
        check_images(images, "batch['images']", views=2)
        self._check_model(model)
        first, second = images[:, 0], images[:, 1]
        p = self.config.patch_size
        num_patches = (first.shape[-2] // p) * (first.shape[-1] // p)
        mask = random_patch_mask(first.shape[0], num_patches, self.config.mask_ratio, device=first.device)
        outputs1, _, _ = model.decode_pair(hide_patches(first, mask, p), second)
        tokens = outputs1[-1]
        if tokens.shape[-1] != self.config.decoder_dim:
            raise ValueError(f"objective.decoder_dim is {self.config.decoder_dim} but the model's decoder tokens are "
                             f"{tokens.shape[-1]} wide")
        loss, terms = completion_loss(self.pixel_head(tokens), first, mask, p, self.config.normalise_targets)
        return loss, {**terms, "total": loss.detach()}
