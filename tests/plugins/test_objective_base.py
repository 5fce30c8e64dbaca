"""The Objective base class, and the contract every registered objective keeps."""

import pytest
import torch
from torch import nn

import geoadapt
from geoadapt.plugins.objectives import Objective, config_or_fields
from geoadapt.plugins.objectives.supervised import SupervisedConfig
from geoadapt.registry import OBJECTIVES


class _OnePhase(Objective):
    def __init__(self):
        super().__init__()
        self.head = nn.Linear(2, 2)


class _TwoPhases(Objective):
    phases = ("flow", "main")


@pytest.mark.parametrize("name", OBJECTIVES.names())
def test_every_registered_objective_is_an_objective_with_named_phases(name):
    target = OBJECTIVES.get(name)
    assert issubclass(target, Objective), name
    assert isinstance(target.phases, tuple) and target.phases and all(isinstance(p, str) for p in target.phases)


def test_a_one_phase_objective_trains_the_models_trainable_parameters_and_its_own():
    model = geoadapt.create_backbone("dust3r_tiny")
    frozen = next(model.parameters())
    frozen.requires_grad_(False)
    objective = _OnePhase()
    groups = objective.parameter_groups(model)
    ids = {id(p) for p in groups["main"]}
    assert set(groups) == {"main"} and id(frozen) not in ids
    assert {id(p) for p in objective.head.parameters()} <= ids
    assert len(ids) == sum(1 for p in model.parameters() if p.requires_grad) + 2


def test_an_objective_of_several_phases_must_say_what_each_trains_and_names_wrong_phases():
    with pytest.raises(NotImplementedError, match="flow.*main"):
        _TwoPhases().parameter_groups(nn.Linear(1, 1))
    with pytest.raises(ValueError, match="'flow', 'main'"):
        _TwoPhases().check_phase("warmup")
    with pytest.raises(NotImplementedError, match="forward"):
        _OnePhase()({"images": torch.zeros(1)}, nn.Linear(1, 1), "main")


def test_config_or_fields_takes_one_or_the_other():
    config = SupervisedConfig(alpha=0.5)
    assert config_or_fields(SupervisedConfig, config, {}) is config
    assert config_or_fields(SupervisedConfig, None, {"alpha": 0.3}).alpha == 0.3
    with pytest.raises(TypeError, match="either a SupervisedConfig"):
        config_or_fields(SupervisedConfig, config, {"alpha": 0.3})
