"""``Dust3rBackbone``: DUSt3R's asymmetric CroCo pair network (``AsymmetricCroCo3DStereo``), official key names.

Pipeline for a pair ``images [B, 2, 3, H, W]`` in [0, 1] (H, W multiples of the patch size):

1. ``(x - 0.5) / 0.5``, then ``patch_embed`` + ``enc_blocks`` (ViT with 2D RoPE) + ``enc_norm``, both views in
   one batch.
2. ``decoder_embed`` on both encodings; then for each layer i, view 0 goes through ``dec_blocks[i]`` and view 1
   through ``dec_blocks2[i]``, each attending to the *previous* layer's tokens of the other view.
3. ``downstream_head1`` on ``[encoder out, block 1, ..., dec_norm(block L)]`` of view 0 gives ``pts3d`` (view 0's
   frame), ``downstream_head2`` on view 1's list gives ``pts3d_in_other_view`` (also view 0's frame). Heads run
   in at least float32, outside autocast.

Injection sites (the one place they are documented; contract in :mod:`geoadapt.backbone_base`):

===== ================= ======= ==================================================================
index name              block   tokens
===== ================= ======= ==================================================================
0     ``decoder_embed`` None    output of ``decoder_embed``: what decoder block 0 consumes
i + 1 ``dec_blocks.i``  i       output of decoder block i (i = 0 .. dec_depth - 1), after its MLP
===== ================= ======= ==================================================================

Every site has width ``dec_embed_dim``. Both decoders share the list: stream 0 is the first decoder
(``dec_blocks``, fed by the first image of the pair), stream 1 the second (``dec_blocks2``, the second image).
The injected tokens are what the next block of *both* decoders consumes (its own stream as queries, the other
stream as cross-attention context) and what enters the head's list (``dec_norm`` still applies to the last
block's injected tokens). ``encode_for_injection`` runs once per stream and forward call, on that stream's
``[0, 1]`` images. With no injector attached the outputs are bit-identical to a model without the calls.
"""

from __future__ import annotations

import contextlib
from typing import Any, Dict, List, Optional, Sequence, Tuple

import torch
import torch.utils.checkpoint
from torch import nn

from geoadapt.backbone_base import GeometryBackbone, InjectionSite
from geoadapt.checks import check_images
from geoadapt.output import GeometryOutput

from .blocks import DecoderBlock, EncoderBlock, PatchEmbed, layer_norm
from .config import Dust3rConfig
from .heads import build_head
from .rope import RoPE2D

__all__ = ["Dust3rBackbone", "normalise_images"]

Grid = Tuple[int, int]
Prediction = Dict[str, torch.Tensor]


def normalise_images(images: torch.Tensor) -> torch.Tensor:
    """``[..., 3, H, W]`` in [0, 1] -> DUSt3R's network input in [-1, 1] (``(x - 0.5) / 0.5``, as the official loader)."""
    # contiguous: a channels-last input would make the patch convolution pick another (equal up to rounding) kernel.
    return ((images - 0.5) / 0.5).contiguous()


class Dust3rBackbone(GeometryBackbone):
    """The DUSt3R pair network (see the module docstring for the pipeline and the injection sites).

    Args:
        config: the architecture; None means the official defaults.
        **kwargs: official constructor arguments, used when ``config`` is None.
    """

    family = "dust3r"
    config_class = Dust3rConfig

    def __init__(self, config: Optional[Dust3rConfig] = None, **kwargs: Any) -> None:
        super().__init__()
        if config is None:
            config = self.config_class.from_kwargs(kwargs)
        elif kwargs:
            raise TypeError("pass either config or keyword arguments, not both")
        self.dust3r_config = config
        self.config = config.to_dict()
        rope = RoPE2D(config.rope_base)
        enc_dim, dec_dim = config.enc_embed_dim, config.dec_embed_dim
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dec_dim))  # CroCo leftover, kept for the state dict
        self.patch_embed = PatchEmbed(config.patch_size, enc_dim)
        self.enc_blocks = nn.ModuleList(EncoderBlock(enc_dim, config.enc_num_heads, config.mlp_ratio, rope)
                                        for _ in range(config.enc_depth))
        self.enc_norm = layer_norm(enc_dim)
        self.decoder_embed = nn.Linear(enc_dim, dec_dim)
        self.dec_blocks = self._decoder_blocks(config, rope)
        self.dec_norm = layer_norm(dec_dim)
        self.dec_blocks2 = self._decoder_blocks(config, rope)
        self.downstream_head1 = self.build_head(config)
        self.downstream_head2 = self.build_head(config)
        self._init_weights()
        self._apply_freeze(config.freeze)
        self.gradient_checkpointing = False
        self._sites = (InjectionSite(0, "decoder_embed", dec_dim, None),) + tuple(
            InjectionSite(i + 1, f"dec_blocks.{i}", dec_dim, i) for i in range(config.dec_depth))

    @staticmethod
    def build_head(config: Dust3rConfig) -> nn.Module:
        """One prediction head of ``config`` (a family with other heads overrides this)."""
        return build_head(config)

    @staticmethod
    def _decoder_blocks(config: Dust3rConfig, rope: RoPE2D) -> nn.ModuleList:
        return nn.ModuleList(DecoderBlock(config.dec_embed_dim, config.dec_num_heads, config.mlp_ratio, rope,
                                          config.norm_im2_in_dec) for _ in range(config.dec_depth))

    def _init_weights(self) -> None:
        """CroCo's initialisation (xavier linears, unit LayerNorms); the second decoder starts as a copy."""
        if self.mask_token.is_meta:  # shapes only (e.g. built to receive a checkpoint): nothing to fill
            return
        nn.init.normal_(self.mask_token, std=0.02)
        nn.init.xavier_uniform_(self.patch_embed.proj.weight.view(self.patch_embed.proj.weight.shape[0], -1))
        for module in (self.enc_blocks, self.enc_norm, self.decoder_embed, self.dec_blocks, self.dec_norm):
            for sub in module.modules():
                if isinstance(sub, nn.Linear):
                    nn.init.xavier_uniform_(sub.weight)
                    nn.init.zeros_(sub.bias)
                elif isinstance(sub, nn.LayerNorm):
                    nn.init.ones_(sub.weight)
                    nn.init.zeros_(sub.bias)
        self.dec_blocks2.load_state_dict(self.dec_blocks.state_dict())

    def _apply_freeze(self, freeze: str) -> None:
        frozen = {"none": [], "mask": [self.mask_token],
                  "encoder": [self.mask_token, *self.patch_embed.parameters(), *self.enc_blocks.parameters()]}
        for parameter in frozen[freeze]:
            parameter.requires_grad_(False)

    @property
    def patch_size(self) -> int:
        return self.dust3r_config.patch_size

    def injection_sites(self) -> Tuple[InjectionSite, ...]:
        return self._sites

    def set_gradient_checkpointing(self, enabled: bool = True) -> "Dust3rBackbone":
        """Recompute the encoder and decoder blocks in backward to save activation memory (training only)."""
        self.gradient_checkpointing = enabled
        return self

    def _run_block(self, block: nn.Module, *args: Any) -> Any:
        if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
            return torch.utils.checkpoint.checkpoint(block, *args, use_reentrant=False)
        return block(*args)

    # --- the network, stage by stage -------------------------------------------------------------------------

    def encode(self, images: torch.Tensor) -> Tuple[torch.Tensor, Grid]:
        """Normalised ``images [N, 3, H, W]`` -> ``(tokens [N, h*w, enc_dim] after enc_norm, grid (h, w))``."""
        tokens, grid = self.patch_embed(images)
        for block in self.enc_blocks:
            tokens = self._run_block(block, tokens, grid)
        return self.enc_norm(tokens), grid

    def decode(self, tokens1: torch.Tensor, tokens2: torch.Tensor, grid1: Grid, grid2: Grid,
               streams: Sequence[List[Any]] = ([], [])) -> Tuple[List[torch.Tensor], List[torch.Tensor]]:
        """Run both decoders; returns the two head input lists ``[encoder out, block 1, ..., dec_norm(block L)]``.

        ``streams`` are the ``encode_for_injection`` results of the first and second image stream.
        """
        sites = self._sites
        if tokens1.shape == tokens2.shape:  # one matrix product for both views
            x1, x2 = self.decoder_embed(torch.cat((tokens1, tokens2))).chunk(2)
        else:
            x1, x2 = self.decoder_embed(tokens1), self.decoder_embed(tokens2)
        x1 = self.inject(sites[0], x1, streams[0], 0)
        x2 = self.inject(sites[0], x2, streams[1], 1)
        outputs1, outputs2 = [tokens1], [tokens2]
        for index, (block1, block2) in enumerate(zip(self.dec_blocks, self.dec_blocks2)):
            x1, x2 = self._run_block(block1, x1, x2, grid1, grid2), self._run_block(block2, x2, x1, grid2, grid1)
            x1 = self.inject(sites[index + 1], x1, streams[0], 0)
            x2 = self.inject(sites[index + 1], x2, streams[1], 1)
            outputs1.append(x1)
            outputs2.append(x2)
        outputs1[-1] = self.dec_norm(outputs1[-1])
        outputs2[-1] = self.dec_norm(outputs2[-1])
        return outputs1, outputs2

    def predict_heads(self, outputs1: List[torch.Tensor], outputs2: List[torch.Tensor], size1: Grid,
                      size2: Grid) -> Tuple[Prediction, Prediction]:
        """The two heads on their token lists, in at least float32 and outside autocast (as the official code)."""
        results = []
        for head, outputs, size in ((self.downstream_head1, outputs1, size1), (self.downstream_head2, outputs2, size2)):
            dtype = torch.promote_types(next(head.parameters()).dtype, torch.float32)
            with _autocast_off(outputs[-1].device):
                results.append(head([tokens.to(dtype) for tokens in outputs], size))
        return results[0], results[1]

    def forward_official(self, img1: torch.Tensor, img2: torch.Tensor) -> Tuple[Prediction, Prediction]:
        """The official ``forward(view1, view2)`` on normalised ``img [B, 3, H, W]`` in [-1, 1].

        Returns ``(res1, res2)``: ``{'pts3d', 'conf'}`` of view 1 and ``{'conf', 'pts3d_in_other_view'}`` of view 2
        (``[B, H, W, 3]`` and ``[B, H, W]``), exactly the official dictionaries (with any further head outputs in
        the head's order, ``pts3d_in_other_view`` last, as upstream). The views may differ in size.
        """
        streams = ([], [])
        if self._injector_names:
            streams = (self.encode_for_injection(img1 * 0.5 + 0.5), self.encode_for_injection(img2 * 0.5 + 0.5))
        if img1.shape == img2.shape:
            tokens, grid1 = self.encode(torch.cat((img1, img2)))
            tokens1, tokens2 = tokens.chunk(2)
            grid2 = grid1
        else:
            (tokens1, grid1), (tokens2, grid2) = self.encode(img1), self.encode(img2)
        outputs1, outputs2 = self.decode(tokens1, tokens2, grid1, grid2, streams)
        res1, res2 = self.predict_heads(outputs1, outputs2, tuple(img1.shape[-2:]), tuple(img2.shape[-2:]))
        res2 = dict(res2)
        res2["pts3d_in_other_view"] = res2.pop("pts3d")
        return res1, res2

    # --- the GeometryBackbone interface ----------------------------------------------------------------------

    def forward(self, images: torch.Tensor) -> GeometryOutput:
        """``images [B, 2, 3, H, W]`` RGB in [0, 1] -> both views' points in view 0's frame and confidences."""
        check_images(images, views=2, patch_size=self.patch_size)
        images = self.cast_images(images)
        return self._pass(images[:, 0], images[:, 1])

    def forward_both_orders(self, images: torch.Tensor) -> Tuple[GeometryOutput, GeometryOutput]:
        """Both orders of the pair in one batch, encoding each image once.

        Returns ``(forward, reverse)``: X^(0;0), X^(1;0) in view 0's frame, and X^(1;1), X^(0;1) in view 1's frame.
        """
        check_images(images, views=2, patch_size=self.patch_size)
        images = self.cast_images(images)
        batch = images.shape[0]
        first, second = images[:, 0], images[:, 1]
        both = self._pass(torch.cat((first, second)), torch.cat((second, first)), encode_once=True)
        return _split_output(both, 0, batch), _split_output(both, batch, 2 * batch)

    def decode_pair(self, view1: torch.Tensor, view2: torch.Tensor,
                    encode_once: bool = False) -> Tuple[List[torch.Tensor], List[torch.Tensor], Grid]:
        """Encode and decode pairs (view1[i], view2[i]) ``[B, 3, H, W]`` in [0, 1], adapters included.

        Returns the two head input lists (``decode``'s) and the token grid. ``encode_once``: view2 is view1 with
        its halves swapped, so each image is encoded once.
        """
        streams = [self.encode_for_injection(view1)]
        if encode_once:  # the injectors' features, too, are computed once per image (the DRM's ResNet)
            streams.append(_roll_batch(streams[0], view1.shape[0] // 2))
            tokens1, grid = self.encode(normalise_images(view1))
            tokens2 = tokens1.roll(tokens1.shape[0] // 2, dims=0)
        else:
            streams.append(self.encode_for_injection(view2))
            tokens, grid = self.encode(normalise_images(torch.cat((view1, view2))))
            tokens1, tokens2 = tokens.chunk(2)
        outputs1, outputs2 = self.decode(tokens1, tokens2, grid, grid, streams)
        return outputs1, outputs2, grid

    def _pass(self, view1: torch.Tensor, view2: torch.Tensor, encode_once: bool = False) -> GeometryOutput:
        """Pairs (view1[i], view2[i]) in [0, 1]. ``encode_once``: view2 is view1 with its halves swapped."""
        outputs1, outputs2, _ = self.decode_pair(view1, view2, encode_once)
        return self.output_from_decoded(outputs1, outputs2, tuple(view1.shape[-2:]))

    def output_from_decoded(self, outputs1: List[torch.Tensor], outputs2: List[torch.Tensor],
                            size: Tuple[int, int]) -> GeometryOutput:
        """The heads on ``decode_pair``'s outputs, for images of ``size`` (H, W): points ``[B, 2, H, W, 3]`` in view
        0's frame and confidences ``[B, 2, H, W]``, as ``forward`` returns them. Any further head outputs (MASt3R's
        descriptors) go to ``extras``, stacked the same way."""
        res1, res2 = self.predict_heads(outputs1, outputs2, size, size)
        extras = {name: torch.stack((res1[name], res2[name]), dim=1) for name in res1 if name not in ("pts3d", "conf")}
        return GeometryOutput(points=torch.stack((res1["pts3d"], res2["pts3d"]), dim=1),
                              conf=torch.stack((res1["conf"], res2["conf"]), dim=1), extras=extras)


def _roll_batch(value: Any, shift: int) -> Any:
    """Every tensor in ``value`` (nested lists / tuples of ``[N, ...]``) rolled by ``shift`` along the batch."""
    if isinstance(value, torch.Tensor):
        return value.roll(shift, dims=0)
    if isinstance(value, (list, tuple)):
        return type(value)(_roll_batch(item, shift) for item in value)
    return value


def _autocast_off(device: torch.device):
    """A context without autocast on ``device`` (nothing to turn off on the meta device, used for counting)."""
    if device.type == "meta":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, enabled=False)


def _split_output(output: GeometryOutput, start: int, stop: int) -> GeometryOutput:
    extras = {key: value[start:stop] if isinstance(value, torch.Tensor) else value
              for key, value in output.extras.items()}
    return GeometryOutput(points=output.points[start:stop], conf=output.conf[start:stop], extras=extras)
