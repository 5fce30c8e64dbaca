"""Seeded procedural noise shared by the synthetic generators (band-limited, so every pattern has a known scale)."""

from __future__ import annotations

import contextlib
from typing import Optional

import numpy as np
import torch

__all__ = ["band_noise_2d", "torch_threads"]


def band_noise_2d(generator: torch.Generator, rows: int, cols: int, wavelengths: tuple[float, ...]) -> torch.Tensor:
    """Unit-std noise fields, one per wavelength (in samples), periodic along both axes.

    One white-noise spectrum is filtered with a Gaussian band around each wavelength, so the octaves are
    independent and the columns wrap around (the tube's angle coordinate).

    Returns:
        ``[len(wavelengths), rows, cols]`` float32.
    """
    white = torch.randn(rows, cols, generator=generator)
    spectrum = torch.fft.rfft2(white)
    freq_r = torch.fft.fftfreq(rows).abs()[:, None]
    freq_c = torch.fft.rfftfreq(cols)[None, :]
    radius = torch.sqrt(freq_r ** 2 + freq_c ** 2)
    fields = []
    for wavelength in wavelengths:
        centre = 1.0 / wavelength
        band = torch.exp(-0.5 * ((radius - centre) / (0.5 * centre)) ** 2)
        field = torch.fft.irfft2(spectrum * band, s=(rows, cols))
        fields.append((field - field.mean()) / (field.std() + 1e-12))
    return torch.stack(fields).float()


@contextlib.contextmanager
def torch_threads(count: Optional[int]):
    """Run the block with ``count`` torch intra-op threads (None: leave the setting alone), then restore it.

    The renderers' tensors are small (one image of rays), so their speed is per-operation overhead; on a busy
    machine, extra threads only add waiting.
    """
    previous = torch.get_num_threads()
    if count is not None and count != previous:
        torch.set_num_threads(count)
    try:
        yield
    finally:
        if torch.get_num_threads() != previous:
            torch.set_num_threads(previous)
