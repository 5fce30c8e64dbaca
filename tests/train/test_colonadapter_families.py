"""colonadapter_pi3_tiny and colonadapter_mast3r_tiny: the ColonAdapter objective trains LoRA + DRM on π³ and
MASt3R unchanged (the same recipe keys as colonadapter_tiny), only adapter weights move, the loss is finite, and
the run folder gives back exactly the model that trained."""

import pytest
import torch

import geoadapt
from geoadapt.plugins.adapter_io import adapter_state_dict
from geoadapt.train import Trainer


@pytest.mark.parametrize("recipe_name, preset", [("colonadapter_pi3_tiny", "pi3_tiny"),
                                                 ("colonadapter_mast3r_tiny", "mast3r_tiny")])
def test_family_trains_its_adapters_for_a_few_steps(recipe_name, preset, synthetic_colon_root, tmp_path):
    recipe = geoadapt.load_recipe(recipe_name, ["train.steps=4", "train.warmup_stage.steps=1", "train.val_every=0"],
                                  environ={"GEOADAPT_SYNTH_COLON_ROOT": str(synthetic_colon_root)})
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    assert trainer.model.preset == preset and trainer.report.base_trainable == 0
    before = {n: p.detach().clone() for n, p in trainer.model.named_parameters()}
    history = trainer.fit()

    assert trainer.bad_steps == 0
    main = [h["main/loss"] for h in history if "main/loss" in h]
    assert len(main) == 4 and all(torch.isfinite(torch.tensor(main)))
    adapters = set(adapter_state_dict(trainer.model))
    changed = {n for n, p in trainer.model.named_parameters() if not torch.equal(p, before[n])}
    assert changed and changed <= adapters, f"base weights changed: {sorted(changed - adapters)[:5]}"
    assert any("lora_B" in n for n in changed) and any(n.startswith("drm.") for n in changed)
    assert (tmp_path / "run" / "adapters.safetensors").is_file()
    restored = geoadapt.load_run(tmp_path / "run")  # MASt3R's head lists layers under two names: both stored
    trained = trainer.model.state_dict()
    assert all(torch.equal(value, trained[key]) for key, value in restored.state_dict().items())
