"""A run that trained nothing, or trained its weights into NaN, ends with an error and writes no adapters."""

import pytest

import geoadapt
from geoadapt.train import Trainer
from geoadapt.train.trainer import NonFiniteLossError


def test_a_run_whose_every_step_was_skipped_fails(write_recipe, tmp_path):
    recipe = geoadapt.load_recipe(write_recipe(steps=3), ["objective.poison_calls=[1,2,3]", "train.phases=[main]"])
    with pytest.raises(NonFiniteLossError, match=r"all 3 steps were skipped for non-finite losses or gradients"):
        Trainer(recipe, tmp_path / "run", progress=False).fit()
    assert not (tmp_path / "run" / "adapters.safetensors").exists()


def test_weights_driven_to_nan_fail_the_run_naming_the_count(write_recipe, tmp_path):
    recipe = geoadapt.load_recipe(write_recipe(steps=3), ["train.optimizer=sgd", "train.lr=1e38",
                                                          "train.momentum=0"])
    with pytest.raises(NonFiniteLossError, match=r"\d+ of \d+ trained values are NaN or inf after step 3, in \d+ "
                                                 r"tensor\(s\) such as .*; no adapters were written"):
        Trainer(recipe, tmp_path / "run", progress=False).fit()
    assert not (tmp_path / "run" / "adapters.safetensors").exists()


def test_a_few_skipped_steps_still_finish(write_recipe, tmp_path):
    recipe = geoadapt.load_recipe(write_recipe(steps=3), ["objective.poison_calls=[2]"])
    trainer = Trainer(recipe, tmp_path / "run", progress=False)
    trainer.fit()
    assert trainer.bad_steps == 1 and (tmp_path / "run" / "adapters.safetensors").is_file()
