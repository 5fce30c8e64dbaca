"""The trainer on stand-in parts: it learns, trains exactly what the recipe says, guards against NaN, accumulates,
checkpoints atomically and resumes exactly."""

import json
import logging
import math

import pytest
import torch

import geoadapt
from geoadapt.train import Trainer
from geoadapt.train.checkpoint import atomic_save, load_checkpoint
from geoadapt.train.trainer import NonFiniteLossError


def _snapshot(module):
    return {name: p.detach().clone() for name, p in module.named_parameters()}


def test_trains_only_adapters_and_objective_nets(write_recipe, tmp_path, caplog):
    recipe = geoadapt.load_recipe(write_recipe(steps=24, warmup_stage={"phases": ["flow"], "steps": 2}))
    with caplog.at_level(logging.INFO, logger="geoadapt.train"):
        trainer = Trainer(recipe, tmp_path / "run", progress=False)
    model_before, objective_before = _snapshot(trainer.model), _snapshot(trainer.objective)
    history = trainer.fit()

    assert "backbone 0 trainable / 1,872 frozen; adapters 64 trainable" in caplog.text
    assert len(history) == 26 and "main/loss" not in history[0] and "main/loss" in history[2]
    main = [h["main/loss"] for h in history[2:]]
    assert sum(main[-4:]) / 4 < 0.9 * sum(main[:4]) / 4  # the objective falls
    for name, value in trainer.model.named_parameters():
        changed = not torch.equal(value, model_before[name])
        assert changed == name.startswith("toy_injector."), name
    assert all(not torch.equal(v, objective_before[n]) for n, v in trainer.objective.named_parameters())
    for name in ("checkpoint.pt", "recipe.yaml", "train_log.jsonl", "val_log.jsonl", "adapters.safetensors"):
        assert (tmp_path / "run" / name).is_file()
    assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "run" / "tb").iterdir())
    validation = json.loads((tmp_path / "run" / "val_log.jsonl").read_text().splitlines()[-1])
    assert validation["step"] == 26 and 0 < validation["depth/abs_rel"] < 1 and "main/depth" in validation


def test_backbone_trainable_patterns_unfreeze_only_what_they_match(write_recipe, tmp_path):
    recipe = geoadapt.load_recipe(write_recipe(steps=2), ["backbone.trainable=[head.*]"])
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    trainable = {name for name, p in trainer.model.named_parameters() if p.requires_grad}
    assert trainable == {"head.weight", "head.bias", "toy_injector.proj.weight", "toy_injector.proj.bias"}
    with pytest.raises(geoadapt.train.RecipeError, match="matches no parameter"):
        Trainer(geoadapt.load_recipe(write_recipe(steps=2), ["backbone.trainable=[heads.*]"]), tmp_path / "x")


def test_the_run_folder_restores_the_trained_base_weights_and_adapters(write_recipe, tmp_path):
    recipe = geoadapt.load_recipe(write_recipe(steps=3), ["backbone.trainable=[head.*]"])
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    trainer.fit()
    restored = geoadapt.load_run(tmp_path / "run")
    images = torch.rand(2, 2, 3, 16, 16)
    trainer.model.eval()
    with torch.no_grad():
        expected, got = trainer.model(images), restored(images)
    assert torch.equal(got.depth, expected.depth) and not restored.training
    fresh = geoadapt.create_backbone("toy_backbone", width=16, patch=4)
    assert not torch.equal(fresh.head.weight, restored.head.weight)


def test_nan_guard_skips_the_step_names_the_term_and_aborts(write_recipe, tmp_path, caplog):
    recipe = geoadapt.load_recipe(write_recipe(steps=4), ["objective.poison_calls=[2]", "train.max_bad_steps=1"])
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    trainer.train_step()
    before = _snapshot(trainer.model)
    with caplog.at_level(logging.WARNING, logger="geoadapt.train"):
        values = trainer.train_step()
    assert "step 2 phase main: non-finite loss, poisoned; update skipped" in caplog.text
    assert trainer.bad_steps == 1 and values["flow/loss"] == values["flow/loss"]  # the flow phase still ran
    assert all(torch.equal(v, before[n]) for n, v in trainer.model.named_parameters())
    trainer.train_step()
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in trainer.model.parameters())

    strict = geoadapt.load_recipe(write_recipe(steps=4), ["objective.poison_calls=[1]", "train.max_bad_steps=0"])
    with pytest.raises(NonFiniteLossError, match="max_bad_steps=0"):
        Trainer(strict, tmp_path / "strict", progress=False).fit()


def test_accumulation_equals_the_larger_batch(write_recipe, tmp_path):
    def weights(batch_size, accumulation, name):
        recipe = geoadapt.load_recipe(write_recipe(name, steps=3, batch_size=batch_size, accumulation=accumulation,
                                                   optimizer="sgd", momentum=0.0, lr=0.1))
        trainer = Trainer(recipe, tmp_path / name, progress=False)
        for _ in range(3):
            trainer.train_step()
        return _snapshot(trainer.model), _snapshot(trainer.objective)

    single, accumulated = weights(4, 1, "single"), weights(2, 2, "accumulated")
    for a, b in zip(single, accumulated):
        for name in a:
            torch.testing.assert_close(a[name], b[name], rtol=1e-5, atol=1e-6)


def test_checkpoint_is_written_atomically(tmp_path):
    path = tmp_path / "checkpoint.pt"
    atomic_save({"version": 1, "value": torch.ones(2)}, path)
    with pytest.raises(Exception):
        atomic_save({"version": 1, "value": lambda: None}, path)  # cannot be pickled, fails mid-write
    assert torch.equal(load_checkpoint(path)["value"], torch.ones(2))
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]  # no temporary file left behind


@pytest.mark.parametrize("workers", [0, 1])
def test_resume_in_process_continues_exactly(write_recipe, tmp_path, read_train_log, workers):
    # The stand-in data flips at random: the flips, too, must come back the same after the resume.
    path = write_recipe(steps=6, checkpoint_every=3, warmup_stage={"phases": ["flow"], "steps": 1})
    workers_key = [f"data.num_workers={workers}"]
    Trainer(geoadapt.load_recipe(path, workers_key), tmp_path / "straight", progress=False).fit()
    first = Trainer(geoadapt.load_recipe(path, ["train.steps=2", *workers_key]), tmp_path / "split", progress=False)
    first.fit()  # 1 warm-up + 2 steps, checkpoint at step 3 (the end)
    resumed = Trainer(geoadapt.load_recipe(path, workers_key), tmp_path / "split", progress=False,
                      resume=tmp_path / "split" / "checkpoint.pt")
    assert resumed.step == 3
    resumed.fit()
    assert read_train_log(tmp_path / "straight") == read_train_log(tmp_path / "split")


def test_resume_refuses_a_checkpoint_of_another_model(write_recipe, tmp_path):
    path = write_recipe(steps=2)
    Trainer(geoadapt.load_recipe(path), tmp_path / "run", progress=False).fit()
    other = geoadapt.load_recipe(path, ["adapters=[]", "backbone.freeze=false"])
    with pytest.raises(ValueError, match="checkpoint does not fit this model"):
        Trainer(other, tmp_path / "other", progress=False, resume=tmp_path / "run")


def test_cli_refuses_to_overwrite_a_run(write_recipe, tmp_path):
    from geoadapt.cli.main import main

    recipe = write_recipe(steps=1)
    assert main(["train", str(recipe), "--out", str(tmp_path / "run"), "--no-progress", "train.lr=0.05"]) == 0
    assert geoadapt.load_recipe(tmp_path / "run" / "recipe.yaml").train.lr == 0.05  # the resolved recipe reloads
    with pytest.raises(SystemExit, match="already holds a run.*--resume"):
        main(["train", str(recipe), "--out", str(tmp_path / "run")])


def test_after_step_sees_every_step_and_cannot_change_the_training(write_recipe, tmp_path, read_train_log):
    path = write_recipe(steps=4, warmup_stage={"phases": ["flow"], "steps": 1})
    Trainer(geoadapt.load_recipe(path), tmp_path / "plain", progress=False).fit()
    seen = []

    def draw_random_numbers(trainer):  # as an evaluation with random augmentations would
        seen.append(trainer.step)
        torch.rand(100)

    Trainer(geoadapt.load_recipe(path), tmp_path / "watched", progress=False).fit(after_step=draw_random_numbers)
    assert seen == [1, 2, 3, 4, 5]
    assert read_train_log(tmp_path / "plain") == read_train_log(tmp_path / "watched")


def test_each_sample_draws_its_augmentation_from_its_own_seed_and_leaves_the_caller_stream(standins):
    from geoadapt.train.trainer import _SeededSamples

    samples = _SeededSamples(standins.ToyFrames("train", (16, 16), 16, flip=True), seed=3)
    torch.manual_seed(0)
    expected_next = torch.rand(())
    torch.manual_seed(0)
    first = [samples[i]["images"] for i in range(8)]
    assert torch.equal(torch.rand(()), expected_next)  # the training stream (dropout) is untouched
    assert all(torch.equal(a, samples[i]["images"]) for i, a in enumerate(first))  # any reader draws the same
    flipped = [not torch.equal(a, samples.dataset[i]["images"]) for i, a in enumerate(first)]
    samples.dataset.flip = False
    unflipped = [samples[i]["images"] for i in range(8)]
    flipped = [not torch.equal(a, b) for a, b in zip(first, unflipped)]
    assert 0 < sum(flipped) < 8  # samples differ in their draws
    samples.dataset.flip = True
    samples.epoch = 1
    assert any(not torch.equal(a, samples[i]["images"]) for i, a in enumerate(first))  # epochs differ too


def test_auto_precision_is_bf16_where_supported_fp16_on_older_gpus_fp32_on_cpu(monkeypatch):
    from geoadapt.train.trainer import autocast_dtype

    assert autocast_dtype("auto", torch.device("cpu")) is None
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *args, **kwargs: True)
    assert autocast_dtype("auto", torch.device("cuda", 0)) == torch.bfloat16
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *args, **kwargs: False)
    assert autocast_dtype("auto", torch.device("cuda", 0)) == torch.float16
    assert autocast_dtype("fp16", torch.device("cpu")) == torch.float16
    assert autocast_dtype("fp32", torch.device("cuda", 0)) is None


@pytest.mark.parametrize("precision,dtype", [("bf16", torch.bfloat16), ("fp16", torch.float16)])
def test_mixed_precision_runs_the_model_under_autocast_and_trains(write_recipe, tmp_path, precision, dtype):
    # max_bad_steps=0: fp16's first steps overflow at the scaler's initial scale; that is no bad step.
    recipe = geoadapt.load_recipe(write_recipe(steps=8), [f"train.precision={precision}", "train.max_bad_steps=0"])
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    seen = []
    trainer.model.register_forward_hook(
        lambda module, args, output: seen.append((torch.is_autocast_enabled("cpu"),
                                                  torch.get_autocast_dtype("cpu"))))
    before = _snapshot(trainer.model)
    history = trainer.fit()
    assert seen and all(state == (True, dtype) for state in seen[:3])  # training forwards (validation follows)
    assert all(math.isfinite(h["main/loss"]) for h in history)
    assert any(not torch.equal(v, before[n]) for n, v in trainer.model.named_parameters())
    scaled = "main/loss_scale" in history[0]
    assert scaled == (precision == "fp16")  # only fp16 goes through a gradient scaler
    if scaled:
        assert history[-1]["main/loss_scale"] < history[0]["main/loss_scale"]  # overflow lowered the scale
    saved = load_checkpoint(tmp_path / "run" / "checkpoint.pt")["scalers"]
    assert (set(saved) == {"flow", "main"}) if scaled else saved == {}
