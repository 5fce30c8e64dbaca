"""Bad recipe values: refused when the recipe is loaded or built, naming the key and the value."""

import pytest

import geoadapt
from geoadapt.train import RecipeError
from geoadapt.run import build_model

ROOT = ["data.root=/unused"]


@pytest.mark.parametrize("override, key", [
    ("train.lr=.nan", "train.lr"), ("train.lr=.inf", "train.lr"), ("train.grad_clip=.nan", "train.grad_clip"),
    ("train.schedule.gamma=.nan", "train.schedule.gamma"), ("train.phase_lr.flow=.nan", "phase_lr.flow"),
])
def test_non_finite_recipe_numbers_are_refused_naming_the_key(override, key):
    with pytest.raises(RecipeError, match=rf"{key} must be a finite number.*(nan|inf)"):
        geoadapt.load_recipe("colonadapter_tiny", [override, *ROOT])


def test_a_misspelled_key_names_the_close_one():
    with pytest.raises(RecipeError, match=r"unknown recipe key train.lrr. Did you mean 'lr'\?"):
        geoadapt.load_recipe("colonadapter_tiny", ["train.lrr=1", *ROOT])


def test_a_value_out_of_range_names_key_and_interval():
    with pytest.raises(RecipeError, match=r"train.lr must be in \(0.0, inf\], got -1"):
        geoadapt.load_recipe("colonadapter_tiny", ["train.lr=-1", *ROOT])


def test_a_missing_data_root_names_the_variable(monkeypatch):
    monkeypatch.delenv("GEOADAPT_SYNTH_COLON_ROOT", raising=False)
    recipe = geoadapt.load_recipe("colonadapter_tiny")
    with pytest.raises(RecipeError, match=r"data.root: \$\{GEOADAPT_SYNTH_COLON_ROOT\} \(or pass data.root=VALUE\)"):
        recipe.require_env()


def test_data_size_off_the_patch_grid_is_refused_when_the_model_is_built():
    recipe = geoadapt.load_recipe("colonadapter_tiny", ["data.size=[60,64]", *ROOT])
    with pytest.raises(RecipeError, match=r"data.size: \[60, 64\] has side 60, not a multiple of backbone "
                                          r"'dust3r_tiny''s patch size 16 \(nearest: 48 or 64\)"):
        build_model(recipe)


def test_data_size_off_the_grid_is_accepted_when_data_patch_size_crops():
    recipe = geoadapt.load_recipe("colonadapter_tiny", ["data.size=[60,64]", "data.patch_size=16", *ROOT])
    assert build_model(recipe).patch_size == 16
