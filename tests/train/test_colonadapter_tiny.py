"""colonadapter_tiny end to end with the real parts (dust3r_tiny, LoRA + DRM, the ColonAdapter objective, SimCol3D
loader on rendered synthetic colon): the objective falls, only adapter and affiliation parameters change, and the
adapter file restores the trained model. In the default suite, since colonadapter_tiny is the recipe CI trains:
about 70 s on a 2-core machine."""

import torch

import geoadapt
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

    torch.manual_seed(recipe.train.seed)  # the same random base weights as the trainer built (pretrained: null)
    fresh = geoadapt.load_adapters(geoadapt.create_backbone("dust3r_tiny"), tmp_path / "run" / "adapters.safetensors")
    images = torch.rand(1, 2, 3, 64, 64)
    trainer.model.eval()
    with torch.no_grad():
        torch.testing.assert_close(fresh.eval()(images).points, trainer.model(images).points)
