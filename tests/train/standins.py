"""Small stand-ins for the parts the trainer builds, registered under ``toy_*`` names.

A tiny backbone with one injection site, a feature-injecting adapter, a two-phase objective with its own nets,
and a data set of deterministic synthetic snippets with ground-truth depth (with a random flip drawn from the
global RNG, so that exact resume also covers augmentation). Run as a script it is the ``geoadapt`` CLI with the
stand-ins registered (used by the subprocess tests, including under torchrun).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from geoadapt.backbone_base import FeatureInjector, GeometryBackbone, InjectionSite
from geoadapt.output import GeometryOutput
from geoadapt.adapters import install_adapter, register_adapter
from geoadapt.plugins.objectives import Objective
from geoadapt.registry import BACKBONES, DATASETS, OBJECTIVES


class ToyBackbone(GeometryBackbone):
    """Patch embedding -> one token MLP block (injection site after it) -> per-pixel depth and confidence."""

    family = "toy"

    def __init__(self, width: int = 16, patch: int = 4) -> None:
        super().__init__()
        self.config = {"width": width, "patch": patch}
        self._patch = patch
        self.patch_embed = nn.Conv2d(3, width, patch, stride=patch)
        self.block = nn.Sequential(nn.Linear(width, width), nn.GELU(), nn.Linear(width, width))
        self.head = nn.Linear(width, 2 * patch * patch)

    @property
    def patch_size(self) -> int:
        return self._patch

    def injection_sites(self):
        return (InjectionSite(index=0, name="block", dim=self.config["width"], block=0),)

    def forward(self, images: torch.Tensor) -> GeometryOutput:
        b, s, _, h, w = images.shape
        flat = images.flatten(0, 1)
        encoded = self.encode_for_injection(flat)
        tokens = self.patch_embed(flat).flatten(2).transpose(1, 2)
        tokens = tokens + self.block(tokens)
        tokens = self.inject(self.injection_sites()[0], tokens, encoded, 0)
        grid_h, grid_w = self.token_grid(h, w)
        maps = self.head(tokens).transpose(1, 2).reshape(b * s, 2 * self._patch ** 2, grid_h, grid_w)
        maps = F.pixel_shuffle(maps, self._patch).reshape(b, s, 2, h, w)
        depth = maps[:, :, 0].exp()
        conf = 1 + maps[:, :, 1].exp()
        v, u = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        points = torch.stack([u * depth, v * depth, depth], dim=-1)
        return GeometryOutput(points=points, conf=conf, depth=depth)


@BACKBONES.register("toy_backbone", override=True)
def build_toy_backbone(pretrained=None, **config):
    return ToyBackbone(**config)


class ToyInjector(FeatureInjector):
    """Adds a zero-initialised projection of the pooled image colour to the tokens."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.proj = nn.Linear(3, width)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def encode(self, images, grid):
        return F.adaptive_avg_pool2d(images, grid).flatten(2).transpose(1, 2)

    def inject(self, site, tokens, encoded, stream):
        return tokens + self.proj(encoded)


@dataclass
class ToyInjectorConfig:
    """The toy injector has nothing to configure."""


def install_toy_injector(model, config):
    model.add_injector("toy_injector", ToyInjector(model.injection_sites()[0].dim))
    return {}


def attach_toy_injector(model):
    return install_adapter(model, "toy_injector", ToyInjectorConfig())


register_adapter("toy_injector", config_class=ToyInjectorConfig, install=install_toy_injector,
                 attach=attach_toy_injector, key_prefix="toy_injector", override=True)


class ToyObjective(Objective):
    """Phase ``flow``: a colour-prediction net on its own; phase ``main``: log-depth regression of the pair.

    ``poison_calls`` (1-based counts of ``main`` calls) return a NaN term, for the NaN-guard test; ``sleep``
    slows every call, so that a subprocess can be killed in the middle of a run.
    """

    phases = ("flow", "main")

    def __init__(self, depth_weight: float = 1.0, poison_calls: Sequence[int] = (), sleep: float = 0.0) -> None:
        super().__init__()
        self.depth_weight = depth_weight
        self.poison_calls = set(poison_calls)
        self.sleep = sleep
        self.flow_net = nn.Conv2d(3, 3, 3, padding=1)
        self.scale_net = nn.Linear(1, 1)
        self._main_calls = 0

    def parameter_groups(self, model):
        return {"flow": list(self.flow_net.parameters()),
                "main": [p for p in model.parameters() if p.requires_grad] + list(self.scale_net.parameters())}

    def forward(self, batch, model, phase):
        if self.sleep:
            time.sleep(self.sleep)
        images = batch["images"]
        if phase == "flow":
            predicted = self.flow_net(images[:, 0])
            loss = (predicted - images[:, 1]).abs().mean()
            return loss, {"flow_l1": loss.detach()}
        self._main_calls += 1
        output = model(images[:, 1:3])
        log_ratio = output.depth[:, 0].log() - batch["depth"][:, 1].log()
        scale = self.scale_net(torch.ones(1, 1)).squeeze()
        depth_term = ((log_ratio + scale) ** 2).mean()
        terms = {"depth": depth_term.detach()}
        loss = self.depth_weight * depth_term
        if self._main_calls in self.poison_calls:
            terms["poisoned"] = torch.tensor(float("nan"))
            loss = loss * float("nan")
        return loss, terms


OBJECTIVES.add("toy_objective", ToyObjective, override=True)


class ToyFrames(torch.utils.data.Dataset):
    """Deterministic snippets of 3 frames with depth; a random horizontal flip from the global torch RNG."""

    def __init__(self, split: str, image_size: Tuple[int, int], length: int, flip: bool) -> None:
        self.split = split
        self.flip = flip
        self.image_size = tuple(image_size)
        self.length = length

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int):
        generator = torch.Generator().manual_seed(index + (0 if self.split == "train" else 10_000))
        h, w = self.image_size
        images = torch.rand(3, 3, h, w, generator=generator)
        depth = 1 + images.mean(1) * 4 + torch.rand(1, generator=generator)
        if self.flip and torch.rand(()) < 0.5:
            images, depth = images.flip(-1), depth.flip(-1)
        return {"images": images, "offsets": torch.tensor([-1, 0, 1]), "K": torch.eye(3).repeat(3, 1, 1),
                "depth": depth}


@dataclass
class ToyFramesSpec:
    units: str = "m"
    depth_cap: float = 10.0

    def open(self, root, split: str = "train", image_size: Sequence[int] = (16, 16), length: int = 16,
             flip: bool = True, strides: Sequence[int] = (1,)):
        return ToyFrames(split, image_size, length, flip)


DATASETS.add("toy_frames", ToyFramesSpec(), override=True)


if __name__ == "__main__":
    torch.set_num_threads(1)
    from geoadapt.cli.main import main

    sys.exit(main(sys.argv[1:]))
