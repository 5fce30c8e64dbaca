"""The recipe schema: every shipped recipe parses; unknown keys, bad types and out-of-range values give the
promised errors."""

from typing import Dict, Optional, Tuple, Union

import pytest
import yaml

import geoadapt
from geoadapt.recipe import RecipeError, list_recipes, parse_recipe
from geoadapt.recipe.schema import _coerce

ENV = {"GEOADAPT_DUST3R_WEIGHTS": "/weights/dust3r.pth", "GEOADAPT_VGGT_WEIGHTS": "/weights/vggt",
       "GEOADAPT_PI3_WEIGHTS": "/weights/pi3", "GEOADAPT_MAST3R_WEIGHTS": "/weights/mast3r.pth",
       "GEOADAPT_SIMCOL3D_ROOT": "/data/simcol3d", "GEOADAPT_SYNTH_COLON_ROOT": "/data/synthetic_colon",
       "GEOADAPT_SCENES_ROOT": "/data/scenes", "GEOADAPT_DEMO_COLON_ROOT": "/data/demo_colon"}


@pytest.mark.parametrize("name", list_recipes())
def test_every_shipped_recipe_parses_and_round_trips(name):
    recipe = geoadapt.load_recipe(name, environ=ENV)
    assert recipe.name == name and recipe.unset_env == {}
    again = parse_recipe(yaml.safe_load(yaml.safe_dump(recipe.to_dict())), name=name)
    assert again.to_dict() == recipe.to_dict()


def test_paper_settings_of_colonadapter():
    recipe = geoadapt.load_recipe("colonadapter", environ=ENV)
    assert recipe.backbone.name == "dust3r_vitl_512_dpt" and recipe.backbone.pretrained == "/weights/dust3r.pth"
    assert [a.name for a in recipe.adapters] == ["lora", "drm"]
    assert recipe.adapters[0].options == {"rank": 16, "alpha": 1.0, "dropout": 0.1, "targets": "colonadapter"}
    assert recipe.adapters[1].options["layers"] == 5
    train = recipe.train
    assert (train.optimizer, train.lr, train.phase_lr, train.epochs, train.batch_size) == ("adam", 1e-4,
                                                                                             {"flow": 1e-4}, 40, 8)
    assert (train.schedule.name, train.schedule.step_size, train.schedule.unit, train.schedule.gamma) == (
        "step", 20, "epoch", 0.5)
    assert recipe.data.options["size"] == [224, 224] and recipe.data.options["flip_probability"] == 0.5
    assert train.warmup_stage.phases == ["flow"]


def test_misspelled_key_names_place_and_close_names():
    with pytest.raises(RecipeError, match=r"train\.optimiser.*Did you mean 'optimizer'"):
        geoadapt.load_recipe("colonadapter_tiny", ["train.optimiser=adam"])
    with pytest.raises(RecipeError, match=r"'adapter'.*Did you mean 'adapters'"):
        parse_recipe({"adapter": [], "backbone": {}, "objective": {}, "data": {}, "train": {}})
    with pytest.raises(RecipeError, match=r"train\.schedule\.gama.*'gamma'"):
        geoadapt.load_recipe("colonadapter_tiny", ["train.schedule.gama=0.1"])


@pytest.mark.parametrize("override, message", [
    ("train.lr=-1", r"train\.lr must be in \(0\.0, inf\], got -1"),
    ("train.batch_size=0", r"train\.batch_size must be in \[1, inf\], got 0"),
    ("train.schedule.gamma=1.5", r"train\.schedule\.gamma must be in \(0\.0, 1\.0\], got 1\.5"),
    ("train.batch_size=two", r"train\.batch_size must be an integer, got 'two'"),
    ("train.precision=fp8", r"train\.precision must be one of 'auto', 'fp32', 'bf16', 'fp16'; got 'fp8'"),
    ("train.epochs=3", r"exactly one of train\.epochs and train\.steps"),
])
def test_bad_values_are_refused_before_building(override, message):
    with pytest.raises(RecipeError, match=message):
        geoadapt.load_recipe("colonadapter_tiny", [override])


@pytest.mark.parametrize("value, annotation, expected", [
    ("1e-4", float, 1e-4), (3, float, 3.0), (2.0, int, 2), ([1, 2], Tuple[int, int], (1, 2)),
    (None, Optional[int], None), ("x", Union[int, str], "x"), ({"a": 1}, Dict[str, float], {"a": 1.0}),
])
def test_values_are_coerced_to_the_field_type(value, annotation, expected):
    coerced = _coerce(value, annotation, "key")
    assert coerced == expected and type(coerced) is type(expected)


@pytest.mark.parametrize("value, annotation, message", [
    (True, int, "must be an integer, got True"), (1, bool, "must be true or false"),
    (3, str, "must be a string, got 3"), ([1], Tuple[int, int], "must be a list of 2 values"),
    ("x", Union[int, float], "must be an integer or a number"),
])
def test_values_of_another_type_are_refused_naming_the_key(value, annotation, message):
    with pytest.raises(RecipeError, match=f"recipe key key {message}"):
        _coerce(value, annotation, "key")
