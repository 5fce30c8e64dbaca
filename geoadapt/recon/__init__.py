"""Multi-view reconstruction: global alignment of pairwise point maps into one scene (DUSt3R-style).

Quick start::

    from geoadapt.recon import global_align, make_pair_graph
    pairs = make_pair_graph(len(frames), "swin-3")           # run the pair model on these (i, j)
    scene = global_align(edges)                               # edges: dicts with i, j, pts_i, pts_j, conf_i, conf_j
    scene.world_from_cam, scene.depth, scene.focal, scene.points

Long videos: :func:`windowed_align` (memory bounded by the window, not the sequence length) and
:class:`WindowChain` (windows chained by Sim(3) on their shared frames, with a residual per link).
"""

from .align import GlobalAligner, Reconstruction, global_align
from .chain import CHAIN_SCALES, ChainLink, WindowChain, WindowScene, links_summary
from .edges import EdgeStack, PairEdge, stack_edges
from .graphs import frame_windows, make_pair_graph, windowed_pair_graph
from .synthetic import SyntheticScene, synthetic_scene
from .windowed import windowed_align

__all__ = [
    "ChainLink",
    "EdgeStack",
    "GlobalAligner",
    "PairEdge",
    "Reconstruction",
    "SyntheticScene",
    "frame_windows",
    "global_align",
    "make_pair_graph",
    "stack_edges",
    "synthetic_scene",
    "windowed_align",
    "windowed_pair_graph",
    "WindowChain",
    "WindowScene",
    "links_summary",
    "CHAIN_SCALES",
]
