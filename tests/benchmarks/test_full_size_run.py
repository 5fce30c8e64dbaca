"""``benchmarks/full_size_run.py``: the real recipe end to end at full size (ViT-L 512_dpt) on the CPU."""

import json

import pytest
import torch
from safetensors import safe_open


@pytest.mark.slow
def test_official_checkpoint_trains_restores_evaluates_and_exports_at_full_size(load_benchmark, tmp_path):
    timings = load_benchmark("full_size_run").run_path(tmp_path, steps=2, frames=4)
    run = tmp_path / "run"
    manifest = json.loads((run / "run.json").read_text())
    assert manifest["pretrained"]["path"].endswith("DUSt3R_ViTLarge_BaseDecoder_512_dpt.pth")
    assert manifest["adapters"] == "adapters.safetensors" and manifest["base"] is None  # frozen base: referenced
    log = [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]
    assert [record["step"] for record in log] == [1, 2] and all(torch.isfinite(torch.tensor(r["main/loss"]))
                                                                for r in log)
    results = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert results["protocols"]["depth"]["metrics"]["num_images"] > 0
    exported = tmp_path / "adapted.safetensors"  # the DRM has no place in the official architecture
    with safe_open(str(exported), framework="pt") as handle:
        keys = set(handle.keys())
    assert any(key.startswith("drm.") for key in keys) and not any("lora_" in key for key in keys)
    assert set(timings) >= {"train_s", "eval_s", "export_s", "peak_rss_gib"}
