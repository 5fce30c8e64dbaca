"""Every command reports bad input as one line naming the key, file or value, with exit status 2; the traceback
only with --debug or GEOADAPT_DEBUG=1."""

import subprocess
import sys

import pytest

from geoadapt.cli.main import main


def _one_line_error(capsys, argv):
    with pytest.raises(SystemExit) as raised:
        main(argv)
    assert raised.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("override, named", [
    ("train.lrr=1", "unknown recipe key train.lrr. Did you mean 'lr'?"),
    ("train.lr=-1", "recipe key train.lr must be in (0.0, inf], got -1"),
    ("train.lr=.nan", "recipe key train.lr must be a finite number, got nan"),
    ("train.phases=[mian]", "recipe key train.phases: ['mian'] not among the phases"),
])
def test_train_recipe_errors_are_one_line(write_recipe, tmp_path, capsys, override, named):
    err = _one_line_error(capsys, ["train", str(write_recipe(steps=1)), "--out", str(tmp_path / "run"), override])
    assert err.startswith("geoadapt train: ") and named in err


def test_train_with_a_missing_data_root_names_the_key(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("GEOADAPT_SYNTH_COLON_ROOT", raising=False)
    err = _one_line_error(capsys, ["train", "colonadapter_tiny", "--out", str(tmp_path / "run")])
    assert "geoadapt train: " in err and "data.root: ${GEOADAPT_SYNTH_COLON_ROOT}" in err


def test_train_into_a_folder_holding_a_run_is_one_line(write_recipe, tmp_path, capsys):
    recipe, out = str(write_recipe(steps=1)), str(tmp_path / "run")
    assert main(["train", recipe, "--out", out, "--no-progress"]) == 0
    capsys.readouterr()
    err = _one_line_error(capsys, ["train", recipe, "--out", out])
    assert "already holds a run (checkpoint.pt, train_log.jsonl" in err and "--overwrite" in err


def test_eval_and_infer_name_the_missing_file(tmp_path, capsys):
    err = _one_line_error(capsys, ["infer", "--backbone", "dust3r_tiny", "--input", str(tmp_path / "none.mp4")])
    assert err.startswith("geoadapt infer: ") and "none.mp4" in err
    err = _one_line_error(capsys, ["eval", "--backbone", "dust3r_tiny", "--data", f"simcol3d:{tmp_path / 'none'}"])
    assert err.startswith("geoadapt eval: ") and str(tmp_path / "none") in err


def test_data_command_refusals_exit_with_status_2(tmp_path, capsys):
    err = _one_line_error(capsys, ["data", "synth-scenes", str(tmp_path / "out"), "--baseline", "0.5", "0.1"])
    assert err.startswith("geoadapt data synth-scenes: --baseline")


def test_debug_shows_the_traceback(tmp_path):
    command = [sys.executable, "-m", "geoadapt.cli.main", "train", "colonadapter_tiny", "train.lrr=1",
               "--out", str(tmp_path / "run")]
    plain = subprocess.run(command, capture_output=True, text=True, timeout=300)
    debug = subprocess.run([*command, "--debug"], capture_output=True, text=True, timeout=300)
    assert plain.returncode == 2 and "Traceback" not in plain.stderr
    assert plain.stderr.strip().splitlines() == ["geoadapt train: unknown recipe key train.lrr. Did you mean 'lr'? "
                                                 + plain.stderr.split("Did you mean 'lr'? ")[1].strip()]
    assert debug.returncode == 1 and "Traceback (most recent call last)" in debug.stderr
    assert "RecipeError: unknown recipe key train.lrr" in debug.stderr
