"""Building from a recipe: component names and options checked first, then the model in the one order (weights,
adapters, freeze, unfreeze), the objective and the input size."""

import pytest
import torch

import geoadapt
from geoadapt.recipe import RecipeError, build_model, build_objective, check_components


def _tiny(*overrides):
    return geoadapt.load_recipe("colonadapter_tiny", ["data.root=unused", *overrides])


def test_component_names_and_options_are_checked_against_the_registries():
    check_components(_tiny())
    with pytest.raises(RecipeError, match=r"objective\.bta.*Did you mean 'beta'"):
        check_components(_tiny("objective.bta=2"))
    with pytest.raises(RecipeError, match=r"adapters\[1\]\.drm\.layer\b.*'layers'"):
        check_components(_tiny("adapters.drm.layer=1"))
    with pytest.raises(RecipeError, match=r"unknown backbone 'dust3r_tny'.*'dust3r_tiny'"):
        check_components(_tiny("backbone.name=dust3r_tny"))
    with pytest.raises(RecipeError, match=r"eval\.protocol: unknown protocol 'pointmaps'.*'pointmap'"):
        check_components(_tiny("eval.protocol=pointmaps"))
    check_components(_tiny("eval.protocol=all"))


def test_the_model_has_its_adapters_trainable_and_its_base_frozen():
    model = build_model(_tiny())
    state = geoadapt.model_state(model)
    assert list(state.adapters) == ["lora", "drm"] and state.description.startswith("dust3r_tiny (random init)")
    trainable = {name for name, p in model.named_parameters() if p.requires_grad}
    assert trainable and all("lora_" in name or name.startswith("drm.") for name in trainable)


def test_trainable_patterns_unfreeze_base_weights_and_a_pattern_matching_nothing_is_refused():
    model = build_model(_tiny("backbone.trainable=[downstream_head1.*]"))
    assert all(p.requires_grad for name, p in model.named_parameters() if name.startswith("downstream_head1."))
    with pytest.raises(RecipeError, match="pattern 'no_such.*' matches no parameter"):
        build_model(_tiny("backbone.trainable=[no_such.*]"))


def test_a_data_size_off_the_patch_grid_is_refused_as_the_model_is_built():
    with pytest.raises(RecipeError, match=r"data\.size: \[48, 60\] has side 60"):
        build_model(_tiny("data.size=[48, 60]"))


def test_the_objective_is_the_class_registered_under_objective_name():
    from geoadapt.registry import OBJECTIVES

    objective = build_objective(_tiny("objective.beta=0.3"))
    assert type(objective) is OBJECTIVES.get("colonadapter") and objective.phases == ("flow", "main")


def test_the_model_goes_where_it_is_asked_and_runs():
    model = build_model(_tiny(), torch.device("cpu")).eval()
    with torch.no_grad():
        assert model(torch.rand(1, 2, 3, 64, 64)).points.shape == (1, 2, 64, 64, 3)
