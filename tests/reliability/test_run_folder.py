"""The run folder: one run at a time, no old run's log mixed in, kills (also during a save) resumed cleanly."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import geoadapt
from geoadapt.train import Trainer
from geoadapt.train.checkpoint import load_checkpoint
from geoadapt.train.run_folder import RunFolderError

STANDINS = Path(__file__).parents[1] / "train" / "standins.py"
ENVIRONMENT = {**os.environ, "OMP_NUM_THREADS": "1"}


def _logged_steps(out):
    return [json.loads(line)["step"] for line in (out / "train_log.jsonl").read_text().splitlines()]


def _train_command(recipe, out, *extra):
    return [sys.executable, str(STANDINS), "train", str(recipe), "--out", str(out), "--no-progress", *extra]


def test_a_second_run_into_a_folder_in_use_is_refused(write_recipe, tmp_path):
    recipe = write_recipe(steps=2)
    first = Trainer(geoadapt.load_recipe(recipe), tmp_path / "run", progress=False)  # holds the folder
    with pytest.raises(RunFolderError, match=rf"run folder {tmp_path / 'run'} is in use by another training run"):
        Trainer(geoadapt.load_recipe(recipe), tmp_path / "run", progress=False)
    first.fit()
    assert _logged_steps(tmp_path / "run") == [1, 2]  # the refused run wrote nothing


def test_a_concurrent_process_is_refused(write_recipe, tmp_path):
    recipe = write_recipe(steps=400, checkpoint_every=400)
    out = tmp_path / "run"
    first = subprocess.Popen(_train_command(recipe, out, "objective.sleep=0.05"), env=ENVIRONMENT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not (out / "train_log.jsonl").exists() and time.monotonic() < deadline:  # logging: it holds the lock
            time.sleep(0.05)
        assert (out / "train_log.jsonl").exists(), "the first run did not start"
        second = subprocess.run(_train_command(recipe, out, "--overwrite", "train.steps=1"), env=ENVIRONMENT,
                                capture_output=True, text=True, timeout=300)
    finally:
        first.kill()
        first.wait()
    assert second.returncode == 2
    assert second.stderr.strip().splitlines()[-1].startswith(f"geoadapt train: run folder {out} is in use")


def test_a_folder_holding_an_old_log_is_refused_and_overwrite_starts_a_fresh_log(write_recipe, tmp_path):
    recipe = write_recipe(steps=2)
    out = tmp_path / "run"
    out.mkdir()
    (out / "train_log.jsonl").write_text(json.dumps({"step": 1, "main/loss": 9.0}) + "\n")  # no checkpoint
    with pytest.raises(RunFolderError, match=r"already holds a run \(train_log.jsonl\); continue it with --resume "
                                             r".*, start it again with --overwrite"):
        Trainer(geoadapt.load_recipe(recipe), out, progress=False)
    Trainer(geoadapt.load_recipe(recipe), out, progress=False, overwrite=True).fit()
    assert _logged_steps(out) == [1, 2]
    assert all(json.loads(line)["main/loss"] != 9.0 for line in (out / "train_log.jsonl").read_text().splitlines())


def test_resume_cuts_the_log_back_to_the_checkpoints_step(write_recipe, tmp_path, read_train_log):
    recipe = write_recipe(steps=6, checkpoint_every=3)
    Trainer(geoadapt.load_recipe(recipe), tmp_path / "straight", progress=False).fit()
    out = tmp_path / "split"
    Trainer(geoadapt.load_recipe(recipe, ["train.steps=3"]), out, progress=False).fit()
    with open(out / "train_log.jsonl", "a") as log:  # what a run killed after step 3's checkpoint had logged
        log.write(json.dumps({"step": 4, "main/loss": 1.0}) + "\n" + '{"step": 5, "main/lo')
    Trainer(geoadapt.load_recipe(recipe), out, progress=False, resume=out).fit()
    assert _logged_steps(out) == [1, 2, 3, 4, 5, 6]
    assert read_train_log(out) == read_train_log(tmp_path / "straight")


def test_sigkill_then_resume_logs_each_step_once_with_the_same_values(write_recipe, tmp_path, read_train_log):
    recipe = write_recipe(steps=10, checkpoint_every=3)
    Trainer(geoadapt.load_recipe(recipe), tmp_path / "straight", progress=False).fit()
    out = tmp_path / "killed"
    process = subprocess.Popen(_train_command(recipe, out, "objective.sleep=0.05"), env=ENVIRONMENT,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300  # the start (importing torch) is slow on a loaded machine; the steps are not
    while process.poll() is None and time.monotonic() < deadline:
        if (out / "train_log.jsonl").exists() and len(_logged_steps(out)) >= 5:
            break
        time.sleep(0.01)
    process.send_signal(signal.SIGKILL)
    process.wait()
    reached = len(_logged_steps(out))
    assert process.returncode == -signal.SIGKILL and 4 < reached < 10, "the kill must land between checkpoints"
    subprocess.run(_train_command(recipe, out, "--resume", str(out)), check=True, env=ENVIRONMENT,
                   capture_output=True, timeout=300)
    assert _logged_steps(out) == list(range(1, 11))
    assert read_train_log(out) == read_train_log(tmp_path / "straight")  # exact: losses, gradients, lrs


KILL_AT_SECOND_SAVE = """
import os, runpy, signal, sys
replace = os.replace
def replace_or_die(source, target):
    if str(target).endswith("checkpoint.pt") and os.path.exists(target):  # the second save
        os.kill(os.getpid(), signal.SIGKILL)
    return replace(source, target)
os.replace = replace_or_die
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def test_a_kill_during_a_save_keeps_the_old_checkpoint_and_the_next_start_removes_the_temporary(
        write_recipe, tmp_path):
    recipe = write_recipe(steps=6, checkpoint_every=2)
    out = tmp_path / "run"
    killed = subprocess.run([sys.executable, "-c", KILL_AT_SECOND_SAVE, *_train_command(recipe, out)[1:]],
                            env=ENVIRONMENT, capture_output=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL
    leftovers = list(out.glob(".checkpoint.pt.*.tmp"))
    assert len(leftovers) == 1 and load_checkpoint(out / "checkpoint.pt")["step"] == 2
    Trainer(geoadapt.load_recipe(recipe), out, progress=False, resume=out).fit()
    assert not list(out.glob(".*.tmp")) and load_checkpoint(out / "checkpoint.pt")["step"] == 6
