"""Pair graphs: which (i, j) frame pairs a pair model (DUSt3R) is run on before global alignment.

Names follow DUSt3R's ``make_pairs``: ``complete``, ``swin-K``, ``logwin-K``, ``oneref-R``. Unlike DUSt3R, the window
graphs do not wrap around the end of the sequence unless ``cyclic=True`` (a video is not a loop).
"""

from __future__ import annotations

from typing import List, Tuple

from ..checks import check_in_range

__all__ = ["make_pair_graph", "windowed_pair_graph", "parse_graph_name", "GRAPH_KINDS"]

GRAPH_KINDS = ("complete", "swin", "logwin", "oneref")
_DEFAULT_PARAMETER = {"complete": None, "swin": 3, "logwin": 3, "oneref": 0}


def parse_graph_name(graph: str) -> Tuple[str, int | None]:
    """Split ``"swin-5"`` into ``("swin", 5)``; a missing number takes DUSt3R's default (3 for windows, 0 for oneref)."""
    if not isinstance(graph, str):
        raise TypeError(f"graph must be a string such as 'complete', 'swin-3', 'logwin-3' or 'oneref-0', "
                        f"got {type(graph).__name__}")
    kind, _, number = graph.partition("-")
    if kind not in GRAPH_KINDS or (kind == "complete" and number):
        raise ValueError(f"graph must be 'complete', 'swin-K', 'logwin-K' or 'oneref-R' (K, R integers), got {graph!r}")
    if not number:
        return kind, _DEFAULT_PARAMETER[kind]
    if not number.isdigit():
        raise ValueError(f"graph {graph!r}: the part after '-' must be a non-negative integer, got {number!r}")
    return kind, int(number)


def make_pair_graph(num_frames: int, graph: str = "complete", *, symmetrize: bool = True,
                    cyclic: bool = False) -> List[Tuple[int, int]]:
    """The list of frame pairs ``(i, j)`` of a pair graph over ``num_frames`` frames.

    Args:
        num_frames: number of frames N (>= 2).
        graph: ``"complete"`` (every pair), ``"swin-K"`` (each frame with its next K frames), ``"logwin-K"`` (each
            frame with the frames at offsets 1, 2, 4, ..., 2^(K-1)), ``"oneref-R"`` (frame R with every other frame).
        symmetrize: also add ``(j, i)`` for every ``(i, j)`` (DUSt3R's default: both orders are predicted).
        cyclic: for ``swin`` / ``logwin``, wrap offsets around the end of the sequence (a closed loop).

    Returns:
        pairs sorted with ``i < j`` first (``(R, j)`` for oneref), then their reverses when ``symmetrize``.
        Edge counts: complete N(N-1)/2, swin-K about N K, logwin-K about N K, oneref N-1 (each doubled when
        symmetrised).
    """
    if isinstance(num_frames, bool) or not isinstance(num_frames, int):
        raise TypeError(f"num_frames must be an int, got {type(num_frames).__name__}")
    check_in_range(num_frames, "num_frames", low=2)
    kind, parameter = parse_graph_name(graph)
    n = num_frames
    if kind == "complete":
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    elif kind == "oneref":
        if parameter >= n:
            raise ValueError(f"graph {graph!r}: reference frame {parameter} is out of range for {n} frames")
        pairs = [(parameter, j) for j in range(n) if j != parameter]
    else:
        if parameter < 1:
            raise ValueError(f"graph {graph!r}: the window K must be >= 1")
        offsets = range(1, parameter + 1) if kind == "swin" else [2 ** k for k in range(parameter)]
        undirected = set()
        for i in range(n):
            for offset in offsets:
                j = (i + offset) % n if cyclic else i + offset
                if j < n and j != i:
                    undirected.add((min(i, j), max(i, j)))
        pairs = sorted(undirected)
    if symmetrize:
        pairs = pairs + [(j, i) for i, j in pairs]
    return pairs


def windowed_pair_graph(num_frames: int, window: int, overlap: int, graph: str = "complete", *,
                        symmetrize: bool = True) -> List[Tuple[int, int]]:
    """The pairs :func:`~geoadapt.recon.windowed_align` needs: ``graph`` inside each window of ``window`` frames.

    Consecutive windows share ``overlap`` frames. With a fixed window the number of pairs grows linearly with
    ``num_frames`` (about ``num_frames / (window - overlap)`` windows), instead of quadratically for a complete graph.

    Returns:
        the sorted union of the windows' pairs (each listed once).
    """
    pairs = set()
    for start, stop in frame_windows(num_frames, window, overlap):
        pairs.update((start + i, start + j) for i, j in make_pair_graph(stop - start, graph, symmetrize=symmetrize))
    return sorted(pairs)


def frame_windows(num_frames: int, window: int, overlap: int) -> List[Tuple[int, int]]:
    """``[(start, stop), ...]`` windows of ``window`` frames covering ``range(num_frames)``, sharing ``overlap``."""
    check_in_range(window, "window", low=2)
    check_in_range(overlap, "overlap", low=1, high=window - 1)
    check_in_range(num_frames, "num_frames", low=2)
    if num_frames <= window:
        return [(0, num_frames)]
    step = window - overlap
    starts = list(range(0, num_frames - window, step)) + [num_frames - window]
    # The last window is moved back to end at the last frame, so every window has `window` frames.
    return [(start, start + window) for start in starts]
