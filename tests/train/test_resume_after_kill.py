"""A run killed with SIGKILL in the middle and resumed logs the same losses, step for step, as a straight run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import geoadapt
from geoadapt.train import Trainer

STANDINS = Path(__file__).with_name("standins.py")


def _command(recipe, out, *extra):
    return [sys.executable, str(STANDINS), "train", str(recipe), "--out", str(out), "--no-progress", *extra]


def _last_step(out_dir):
    path = out_dir / "train_log.jsonl"
    if not path.exists():
        return 0
    lines = path.read_text().splitlines()
    return json.loads(lines[-1])["step"] if lines and lines[-1].endswith("}") else 0


def test_sigkill_then_resume_gives_the_same_losses(write_recipe, tmp_path, read_train_log):
    steps = 16
    recipe = write_recipe(steps=steps, checkpoint_every=4, warmup_stage={"phases": ["flow"], "steps": 2})
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    Trainer(geoadapt.load_recipe(recipe), tmp_path / "straight", progress=False).fit()  # in-process reference

    killed = tmp_path / "killed"
    process = subprocess.Popen(_command(recipe, killed, "objective.sleep=0.02"), env=environment,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while _last_step(killed) < 10 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    process.send_signal(signal.SIGKILL)
    process.wait()
    reached = _last_step(killed)
    assert process.returncode == -signal.SIGKILL and 8 < reached < steps + 2, "the kill must land mid-run"

    subprocess.run(_command(recipe, killed, "objective.sleep=0.02", "--resume", str(killed / "checkpoint.pt")),
                   check=True, env=environment, capture_output=True, timeout=120)
    straight, resumed = read_train_log(tmp_path / "straight"), read_train_log(killed)
    assert sorted(resumed) == list(range(1, steps + 3))
    for step in straight:  # exact equality: same losses, terms, gradient norms and learning rates
        assert resumed[step] == straight[step], f"step {step} differs after resuming"
