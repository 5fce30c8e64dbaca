"""Training, ``geoadapt eval`` / ``infer`` (``load_model``) and a run folder build one recipe into the same model."""

import pytest
import torch

import geoadapt
from geoadapt.eval.loading import load_model
from geoadapt.run import load_run
from geoadapt.train import Trainer


def _same_model(first, second):
    """Equal state dicts (names and values) and equal outputs on one input."""
    ours, theirs = first.state_dict(), second.state_dict()
    assert list(ours) == list(theirs)
    assert all(torch.equal(ours[key], theirs[key]) for key in ours)
    images = torch.rand(1, 2, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(first.eval()(images).points, second.eval()(images).points)


def test_train_and_eval_build_the_identical_model_from_one_recipe(synthetic_colon_root, tmp_path, monkeypatch):
    monkeypatch.setenv("GEOADAPT_SYNTH_COLON_ROOT", str(synthetic_colon_root))
    recipe = geoadapt.load_recipe("colonadapter_tiny", ["train.steps=1", "train.warmup_stage=null"])
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    torch.manual_seed(recipe.train.seed)  # the trainer draws the fresh adapters from this seed, so must eval
    with pytest.warns(UserWarning, match="randomly initialised"):
        loaded = load_model(recipe="colonadapter_tiny", device="cpu")
    _same_model(trainer.model, loaded.model)
    assert geoadapt.model_state(loaded.model).adapters.keys() == geoadapt.model_state(trainer.model).adapters.keys()


def test_the_trained_run_comes_back_identical_through_eval_and_load_run(synthetic_colon_root, tmp_path, monkeypatch):
    monkeypatch.setenv("GEOADAPT_SYNTH_COLON_ROOT", str(synthetic_colon_root))
    recipe = geoadapt.load_recipe("colonadapter_tiny", ["train.steps=1", "train.warmup_stage=null"])
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    trainer.fit()
    _same_model(trainer.model, load_model(run=tmp_path / "run", device="cpu").model)
    _same_model(trainer.model, load_run(tmp_path / "run"))
