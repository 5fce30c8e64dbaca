"""Plot a training run's ``train_log.jsonl`` as a small PNG: chosen terms, averaged over blocks of steps.

    python benchmarks/plot_train_log.py runs/pretrain_match/train_log.jsonl --out docs/images/pretrain_mini_log.png \
        --keys main/regr3d_1 main/regr3d_2 main/match_accuracy --block 100

A run's full log is large (a line a step); the picture is what the docs keep of it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Dict, List, Sequence, Tuple


def block_means(rows: Sequence[Dict[str, float]], key: str, block: int) -> Tuple[List[int], List[float]]:
    """``(last step of each block, mean of key over the block)`` over the rows that have ``key``."""
    points = [(row["step"], row[key]) for row in rows if key in row]
    steps, means = [], []
    for start in range(0, len(points), block):
        chunk = points[start:start + block]
        steps.append(chunk[-1][0])
        means.append(sum(value for _, value in chunk) / len(chunk))
    return steps, means


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log", type=Path, help="a run's train_log.jsonl")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--keys", nargs="+", default=["main/loss"], help="logged terms to plot")
    parser.add_argument("--block", type=int, default=100, help="steps averaged per point")
    args = parser.parse_args()
    rows = [json.loads(line) for line in args.log.read_text().splitlines() if line.strip()]
    missing = [key for key in args.keys if not any(key in row for row in rows)]
    if missing:
        raise SystemExit(f"{args.log} logs no {', '.join(missing)}; it logs {sorted(set().union(*rows))}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 3.2))
    for key in args.keys:
        axis.plot(*block_means(rows, key, args.block), label=key.split("/")[-1])
    axis.set_xlabel("step"), axis.set_title(f"{args.log.parent.name}: means over {args.block} steps", fontsize=9)
    axis.legend(fontsize=8), axis.grid(alpha=0.3)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=80, bbox_inches="tight")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
