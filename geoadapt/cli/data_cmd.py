"""``geoadapt data``: write synthetic data sets to disk.

    geoadapt data synth-colon OUT --sequences N --frames F --size 256 --seed S
        SimCol3D layout (read back with the ``simcol3d`` data set): sequence i (from 0) is rendered from seed
        S + i and written as ``OUT/SyntheticColon_<i+1>/Frames_S<i+1>/...`` with its own ``cam.txt`` (every
        sequence draws its own field of view) and ``params_S<i+1>.json`` holding the seed and every parameter.
    geoadapt data synth-scenes OUT --scenes N --views V --size 128 --seed S [--baseline LOW HIGH]
            [--layouts room corridor tunnel] [--jobs J]
        generic textured scenes in the ``synthetic_scenes`` layout (see geoadapt.data.scenes_io); ``--baseline``
        sets the range of the camera step between views (a fraction of the distance to the target), ``--layouts``
        the layouts drawn from.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from functools import partial
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("data", help="write synthetic data sets (colonoscopy, generic scenes)")
    commands = parser.add_subparsers(dest="data_command", metavar="DATA_COMMAND", required=True)

    colon = commands.add_parser("synth-colon", help="render synthetic colonoscopy sequences in the SimCol3D layout")
    colon.add_argument("out", type=Path, help="output folder (created)")
    colon.add_argument("--sequences", type=int, default=1, help="number of sequences (default 1)")
    colon.add_argument("--frames", type=int, default=100, help="frames per sequence (default 100)")
    colon.add_argument("--size", type=int, default=256, help="square image side in pixels (default 256)")
    colon.add_argument("--seed", type=int, default=0, help="sequence i uses seed SEED + i (default 0)")
    colon.add_argument("--threads", type=int, default=1, help="torch threads while rendering (default 1)")

    scenes = commands.add_parser("synth-scenes", help="render generic textured scenes (rooms, corridors, tunnels)")
    scenes.add_argument("out", type=Path, help="output folder (created)")
    scenes.add_argument("--scenes", type=int, default=10, help="number of scenes (default 10)")
    scenes.add_argument("--views", type=int, default=2, help="overlapping views per scene (default 2: a pair)")
    scenes.add_argument("--size", type=int, default=128, help="square image side in pixels (default 128)")
    scenes.add_argument("--baseline", type=float, nargs=2, default=(0.1, 0.4), metavar=("LOW", "HIGH"),
                        help="range of the camera step between views, as a fraction of the distance to the "
                             "target (default 0.1 0.4)")
    scenes.add_argument("--layouts", nargs="+", default=["room"], metavar="LAYOUT",
                        help="layouts each scene's is drawn from: room, corridor, tunnel (default room)")
    scenes.add_argument("--seed", type=int, default=0, help="scene i uses seed SEED + i (default 0)")
    scenes.add_argument("--threads", type=int, default=1, help="torch threads while rendering (default 1)")
    scenes.add_argument("--jobs", type=int, default=1,
                        help="processes rendering at once (default 1); a scene depends only on its seed, so the "
                             "files are the same for any number")
    return parser


def _positive(args: argparse.Namespace, *names: str) -> None:
    for name in names:
        if getattr(args, name) < 1:
            raise SystemExit(f"geoadapt data {args.data_command}: --{name} must be >= 1, got {getattr(args, name)}")


def _render_scene_file(out: Path, seed: int, size: int, views: int, threads: int, baseline: tuple, layouts: tuple,
                       index: int) -> Path:
    """Render scene ``index`` (seed ``seed + index``) into ``out/scene_<index>``: one unit of ``--jobs`` work."""
    from ..data.scenes_io import write_scene
    from ..data.synthetic import render_scene

    scene = render_scene(seed + index, size, size, num_views=views, num_threads=threads, baseline_range=baseline,
                         layouts=layouts)
    return write_scene(out / f"scene_{index:05d}", scene)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.data_command == "synth-colon":
        from ..data.simcol import write_simcol_sequence
        from ..data.synthetic import render_colon_sequence

        _positive(args, "sequences", "frames", "size")
        args.out.mkdir(parents=True, exist_ok=True)
        for i in tqdm(range(args.sequences), desc="sequences", unit="seq"):
            name = f"S{i + 1}"
            sequence = render_colon_sequence(args.seed + i, args.frames, args.size, args.size, name=name,
                                             progress=True, num_threads=args.threads)
            folder = args.out / f"SyntheticColon_{i + 1}"
            write_simcol_sequence(folder, name, sequence.images, sequence.depth, sequence.world_from_cam,
                                  sequence.K[0])
            (folder / f"params_{name}.json").write_text(json.dumps(sequence.params, indent=1) + "\n")
        print(f"wrote {args.sequences} sequence(s) of {args.frames} frames to {args.out} (SimCol3D layout)")
        return 0
    if args.data_command == "synth-scenes":
        _positive(args, "scenes", "views", "size", "jobs")
        if not 0.0 <= args.baseline[0] <= args.baseline[1]:
            raise SystemExit(f"geoadapt data synth-scenes: --baseline LOW HIGH needs 0 <= LOW <= HIGH, got "
                             f"{args.baseline[0]} {args.baseline[1]}")
        from ..data.synthetic import LAYOUTS

        unknown = sorted(set(args.layouts) - set(LAYOUTS))
        if unknown:
            raise SystemExit(f"geoadapt data synth-scenes: unknown --layouts {unknown}; choose from {list(LAYOUTS)}")
        args.out.mkdir(parents=True, exist_ok=True)
        render_one = partial(_render_scene_file, args.out, args.seed, args.size, args.views, args.threads,
                             tuple(args.baseline), tuple(args.layouts))
        with ProcessPoolExecutor(args.jobs) if args.jobs > 1 else nullcontext() as pool:
            written = (pool.map(render_one, range(args.scenes), chunksize=8) if pool is not None
                       else map(render_one, range(args.scenes)))
            for _ in tqdm(written, total=args.scenes, desc="scenes", unit="scene"):
                pass
        print(f"wrote {args.scenes} scene(s) of {args.views} views to {args.out}")
        return 0
    raise SystemExit(f"unknown data command {args.data_command!r}")
