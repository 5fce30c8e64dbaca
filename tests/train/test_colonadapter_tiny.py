"""colonadapter_tiny end to end with the real parts (dust3r_tiny, LoRA + DRM, the ColonAdapter objective, SimCol3D
loader on rendered synthetic colon): the objective falls, only adapter and affiliation parameters change, and the
run folder restores the trained model, which ``geoadapt eval --run`` evaluates and ``geoadapt export`` writes. In
the default suite, since colonadapter_tiny is the recipe CI trains: about 70 s on a 2-core machine."""

import json

import pytest
import torch

import geoadapt
from geoadapt.cli.main import main as geoadapt_cli
from geoadapt.export import load_exported
from geoadapt.plugins.adapter_io import adapter_state_dict
from geoadapt.train import Trainer


def test_colonadapter_tiny_adapts(synthetic_colon_root, tmp_path):
    recipe = geoadapt.load_recipe("colonadapter_tiny", ["train.steps=20", "train.warmup_stage.steps=2",
                                                        "train.val_every=0"],
                                  environ={"GEOADAPT_SYNTH_COLON_ROOT": str(synthetic_colon_root)})
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    model_before = {n: p.detach().clone() for n, p in trainer.model.named_parameters()}
    objective_before = {n: p.detach().clone() for n, p in trainer.objective.named_parameters()}
    history = trainer.fit()

    assert trainer.bad_steps == 0
    main = [h["main/loss"] for h in history if "main/loss" in h]
    flow = [h["flow/loss"] for h in history]
    assert len(main) == 20 and sum(main[-5:]) < 0.95 * sum(main[:5])
    assert sum(flow[-5:]) < sum(flow[:5])

    adapter_names = set(adapter_state_dict(trainer.model))
    changed = {n for n, p in trainer.model.named_parameters() if not torch.equal(p, model_before[n])}
    assert changed <= adapter_names, f"base weights changed: {sorted(changed - adapter_names)[:5]}"
    assert any("lora_B" in n for n in changed) and any(n.startswith("drm.") for n in changed)
    assert len(changed) > 0.5 * len([n for n, _ in trainer.model.named_parameters() if n in adapter_names])
    assert any(not torch.equal(p, objective_before[n]) for n, p in trainer.objective.named_parameters())

    restored = geoadapt.load_run(tmp_path / "run")  # the random base weights are stored in the run
    images = torch.rand(1, 2, 3, 64, 64)
    trainer.model.eval()
    with torch.no_grad():
        torch.testing.assert_close(restored(images).points, trainer.model(images).points)

    # The user's next steps, through the command line: evaluate the run, export it.
    assert geoadapt_cli(["eval", "--run", str(tmp_path / "run"), "--data", f"simcol3d:{synthetic_colon_root}",
                         "--split", "S5", "--protocol", "depth", "--device", "cpu", "--out", str(tmp_path / "eval"),
                         "--no-progress"]) == 0
    results = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert results["settings"]["model"].startswith(f"run {tmp_path / 'run'}")
    assert results["protocols"]["depth"]["metrics"]["num_images"] > 0
    with pytest.warns(UserWarning, match="cannot hold the DetailRestorationModule"):
        assert geoadapt_cli(["export", str(tmp_path / "run"), "--format", "dust3r-pth", "--out",
                             str(tmp_path / "adapted.pth")]) == 0
    with torch.no_grad():
        torch.testing.assert_close(load_exported(tmp_path / "adapted.safetensors")(images).points,
                                   trainer.model(images).points, rtol=1e-5, atol=1e-5)
