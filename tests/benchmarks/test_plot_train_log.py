"""``benchmarks/plot_train_log.py``: block means of a logged term, and a picture from a real log file."""

import json
import subprocess
import sys
from pathlib import Path


def test_block_means_average_each_block_and_skip_rows_without_the_key(load_benchmark):
    plot = load_benchmark("plot_train_log")
    rows = [{"step": step, "main/loss": float(step)} for step in range(1, 6)] + [{"step": 6}]
    assert plot.block_means(rows, "main/loss", 2) == ([2, 4, 5], [1.5, 3.5, 5.0])


def test_the_script_writes_a_png_and_names_a_missing_key(tmp_path):
    log = tmp_path / "train_log.jsonl"
    log.write_text("".join(json.dumps({"step": step, "main/loss": 1.0 / step}) + "\n" for step in range(1, 30)))
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "plot_train_log.py"
    out = tmp_path / "log.png"
    subprocess.run([sys.executable, str(script), str(log), "--out", str(out), "--block", "5"], check=True)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    failed = subprocess.run([sys.executable, str(script), str(log), "--out", str(out), "--keys", "main/nothing"],
                            capture_output=True, text=True)
    assert failed.returncode != 0 and "logs no main/nothing" in failed.stderr
