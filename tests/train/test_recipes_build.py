"""Every shipped recipe builds: its component names and options are accepted by the registries, and its model and
objective are constructed (ViT-L / VGGT-1B presets on the meta device, without weights); colonadapter_tiny builds
whole, data included, on the rendered synthetic colon set."""

import pytest
import torch

import geoadapt
from geoadapt.recipe import build_model, build_objective, check_components, list_recipes
from geoadapt.train import Trainer
from geoadapt.train.parameters import parameter_report

# The adaptation recipes of the large presets (ViT-L DUSt3R, VGGT-1B); the CPU-sized ones are tested apart.
ADAPTATION = [name for name in list_recipes()
              if name.startswith("colonadapter") and not name.endswith("_tiny") and name != "colonadapter_demo"]


@pytest.mark.parametrize("name", ADAPTATION)
def test_adaptation_recipes_build_on_the_meta_device(name):
    recipe = geoadapt.load_recipe(name, ["backbone.pretrained=null"], environ={"GEOADAPT_SIMCOL3D_ROOT": "/data"})
    check_components(recipe)
    with torch.device("meta"):
        model = build_model(recipe)
        objective = build_objective(recipe)
    report = parameter_report(model, objective)
    assert report.base_trainable == 0 and report.base_frozen > 500e6  # ViT-L DUSt3R / VGGT-1B, all frozen
    assert 0 < report.adapter_trainable < 0.15 * report.base_frozen and report.adapter_frozen == 0
    assert {p.requires_grad for p in objective.parameters()} == {True}


def test_colonadapter_demo_builds_on_the_bundled_model_with_the_base_frozen():
    recipe = geoadapt.load_recipe("colonadapter_demo", environ={"GEOADAPT_DEMO_COLON_ROOT": "/data"})
    check_components(recipe)
    report = parameter_report(build_model(recipe), build_objective(recipe))
    assert recipe.backbone.pretrained == "bundled"
    assert report.base_trainable == 0 and report.base_frozen > 5e6 and report.adapter_trainable > 0


def test_pretrain_mini_builds_with_every_base_weight_trainable():
    recipe = geoadapt.load_recipe("pretrain_mini", environ={"GEOADAPT_SCENES_ROOT": "/data"})
    check_components(recipe)
    with torch.device("meta"):
        report = parameter_report(build_model(recipe), build_objective(recipe))
    assert report.base_frozen == 0 and report.base_trainable > 1e6 and report.adapter_trainable == 0


def test_pretrain_mini_croco_trains_the_backbone_and_its_pixel_head():
    recipe = geoadapt.load_recipe("pretrain_mini_croco", environ={"GEOADAPT_SCENES_ROOT": "/data"})
    check_components(recipe)
    with torch.device("meta"):
        model, objective = build_model(recipe), build_objective(recipe)
        report = parameter_report(model, objective)
    assert report.base_frozen == 0 and report.base_trainable > 1e6 and report.adapter_trainable == 0
    assert objective.pixel_head.out_features == model.patch_size ** 2 * 3
    assert objective.pixel_head.in_features == model.dust3r_config.dec_embed_dim


def test_the_croco_stage_feeds_the_regression_stage(tmp_path):
    """Two-stage pretraining: pretrain_mini_croco's backbone.safetensors is pretrain_mini's starting point."""
    from geoadapt.data import write_scene
    from geoadapt.data.synthetic import render_scene

    for seed in range(2):
        write_scene(tmp_path / "scenes" / f"scene_{seed:04d}", render_scene(seed, 128, 128, num_views=2))
    environ = {"GEOADAPT_SCENES_ROOT": str(tmp_path / "scenes")}
    small = ["train.steps=1", "train.batch_size=2", "train.device=cpu"]
    croco = Trainer(geoadapt.load_recipe("pretrain_mini_croco", small, environ=environ), tmp_path / "croco",
                    progress=False)
    history = croco.fit()
    assert history[0]["main/completion_mse"] > 0 and history[0]["main/hidden_share"] == pytest.approx(58 / 64)
    stage_one = tmp_path / "croco" / "backbone.safetensors"
    regression = Trainer(geoadapt.load_recipe("pretrain_mini", small + [f"backbone.pretrained={stage_one}"],
                                              environ=environ), tmp_path / "regression", progress=False)
    for name, value in croco.model.state_dict().items():
        assert torch.equal(regression.model.state_dict()[name], value), name


@pytest.mark.slow
def test_pretrain_mini_trains_the_whole_backbone_and_ships_it(tmp_path):
    from geoadapt.data import write_scene
    from geoadapt.data.synthetic import render_scene

    for seed in range(4):
        write_scene(tmp_path / "scenes" / f"scene_{seed:04d}", render_scene(seed, 128, 128, num_views=2))
    recipe = geoadapt.load_recipe("pretrain_mini", ["train.steps=2", "train.batch_size=2", "train.device=cpu"],
                                  environ={"GEOADAPT_SCENES_ROOT": str(tmp_path / "scenes")})
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    assert trainer.report.base_frozen == 0 and trainer.report.adapter_trainable == 0 and trainer.phases == ("main",)
    history = trainer.fit()
    assert len(history) == 2 and all(torch.isfinite(torch.tensor(h["main/loss"])) for h in history)
    shipped = geoadapt.create_backbone("dust3r_mini", pretrained=str(tmp_path / "run" / "backbone.safetensors"))
    for name, value in trainer.model.state_dict().items():
        assert torch.equal(shipped.state_dict()[name], value), name


def test_colonadapter_tiny_builds_whole(synthetic_colon_root, tmp_path):
    recipe = geoadapt.load_recipe("colonadapter_tiny", environ={"GEOADAPT_SYNTH_COLON_ROOT": str(synthetic_colon_root)})
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    assert trainer.model.preset == "dust3r_tiny" and trainer.phases == ("flow", "main")
    assert trainer.report.base_trainable == 0 and trainer.report.adapter_trainable > 0
    assert len(trainer.dataset) == 8 and trainer.steps_per_epoch == 4  # 2 sequences x 4 snippets, batch 2
    assert trainer.total_steps == 45  # 5 warm-up steps of the flow net, then 40
    flow = {id(p) for p in trainer.groups["flow"]}
    assert flow == {id(p) for p in trainer.objective.flow_net.parameters()}
    assert not flow & {id(p) for p in trainer.groups["main"]}


def test_colonadapter_tiny_without_its_data_names_the_variable():
    recipe = geoadapt.load_recipe("colonadapter_tiny", environ={})
    with pytest.raises(geoadapt.train.RecipeError, match=r"data\.root: \$\{GEOADAPT_SYNTH_COLON_ROOT\}"):
        Trainer(recipe, "unused")
