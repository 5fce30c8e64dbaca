"""DDP through torchrun with 2 CPU processes (gloo) equals one process with the doubled batch."""

import os
import subprocess
import sys
from pathlib import Path

import torch

import geoadapt
from geoadapt.train import Trainer

STANDINS = Path(__file__).with_name("standins.py")

# float32 sums over a batch split in two (and averaged by all-reduce) differ from sums over the whole batch in
# the last bits; after a few SGD steps the weights agree to about 1e-7. The stated tolerance:
TOLERANCE = dict(rtol=1e-5, atol=1e-6)


# Random flips on: each sample draws its flip from its own seed, so the two processes' shards are augmented as the
# single process augments the whole batch.
OVERRIDES = ["data.flip=true"]


def _train_distributed(recipe, out, processes, batch_size):
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={processes}",
               str(STANDINS), "train", str(recipe), "--out", str(out), "--no-progress",
               f"train.batch_size={batch_size}", *OVERRIDES]
    result = subprocess.run(command, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True,
                            timeout=180)
    assert result.returncode == 0, result.stderr[-3000:]
    return torch.load(out / "checkpoint.pt", weights_only=True)


def test_two_gloo_processes_equal_one_with_the_doubled_batch(write_recipe, tmp_path):
    recipe = write_recipe(steps=4, optimizer="sgd", momentum=0.5, lr=0.1, checkpoint_every=4)
    Trainer(geoadapt.load_recipe(recipe, [*OVERRIDES, "train.batch_size=4"]), tmp_path / "single",
            progress=False).fit()
    single = torch.load(tmp_path / "single" / "checkpoint.pt", weights_only=True)
    distributed = _train_distributed(recipe, tmp_path / "ddp", 2, 2)
    assert distributed["world_size"] == 2 and distributed["step"] == single["step"] == 4
    for part in ("model", "objective"):
        assert single[part].keys() == distributed[part].keys()
        for name, value in single[part].items():
            torch.testing.assert_close(distributed[part][name], value, **TOLERANCE, msg=f"{part}.{name}")
    moved = [name for name, value in single["model"].items() if name.startswith("toy_injector")]
    assert moved and any(single["model"][n].abs().sum() > 0 for n in moved)  # training did move the adapter
