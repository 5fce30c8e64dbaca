"""The ColonAdapter objective's loss and every logged term on a fixed tiny batch, against values recorded before its
terms became registered functions (``colonadapter_terms.json``); and swapping or dropping a term by recipe.

Rewrite the recorded values only for an intended change of the objective: ``GEOADAPT_RECORD_TERMS=1 pytest`` this
file.
"""

import importlib
import json
import os
from pathlib import Path

import pytest
import torch

import geoadapt
from geoadapt.geometry import axis_angle_to_matrix, se3_from_rotation_translation
from geoadapt.plugins.affiliation.pose_alignment import Alignment
from geoadapt.plugins.objectives import ColonAdapterConfig, ColonAdapterObjective
from geoadapt.registry import OBJECTIVE_TERMS, OBJECTIVES

RECORDED = Path(__file__).with_name("colonadapter_terms.json")
PAIR_GEOMETRY = importlib.import_module("geoadapt.plugins.objectives.pair_geometry")  # the module, not its function

SCENARIOS = {
    "defaults": {},
    "paper_eq5_one_scale": {"lambda_photo_centre": 0.0, "scales": 1},
    "known_intrinsics": {"known_intrinsics": True, "scales": 2},
    "pose_alignment_focal": {"pose_alignment_steps": (3, 2), "pose_alignment_focal": True,
                             "lambda_focal_alignment": 0.1, "scales": 2},
}


def _objective(tiny_encoder, **options):
    torch.manual_seed(1)
    nets = {f"{net}_options": {"encoder": dict(tiny_encoder)} for net in ("flow_net", "appearance_net", "pose_net")}
    return ColonAdapterObjective(**nets, **options)


def _snippet(plane_pair):
    pair = plane_pair()
    back = plane_pair(motion=(-0.02, 0.03, -0.01, -0.1, -0.05, -0.01))
    return {"images": torch.stack([back.image1, pair.image0, pair.image1], dim=1),
            "offsets": torch.tensor([[-1, 0, 1]]), "K": torch.stack([pair.K] * 3, dim=1)}


def _values(objective, batch, phase):
    """Loss, every term, and the gradient norms of the backbone and the pose net, as floats."""
    torch.manual_seed(0)
    backbone = geoadapt.create_backbone("dust3r_tiny")
    loss, terms = objective(batch, backbone, phase)
    loss.backward()
    values = {"loss": float(loss.detach()), **{f"term.{name}": float(value.detach()) for name, value in terms.items()}}
    if phase == "main":
        for name, module in (("backbone", backbone), ("pose_net", objective.pose_net)):
            values[f"grad.{name}"] = float(torch.stack([p.grad.norm() for p in module.parameters()
                                                        if p.grad is not None]).norm())
    return values


def _all_values(tiny_encoder, plane_pair):
    batch = _snippet(plane_pair)
    values = {name: _values(_objective(tiny_encoder, **options), batch, "main") for name, options in SCENARIOS.items()}
    values["flow_phase"] = _values(_objective(tiny_encoder), batch, "flow")
    return values


def _fixed_alignment(target, source, depth, K, initial, **options):
    """A stand-in for the photometric alignment with a fixed outcome: Adam's first steps move each parameter by
    about ``lr * sign(gradient)``, so on this plane, whose pose has near-flat directions, the fitted pose follows
    rounding (other CPUs' kernels moved the gradient norms by up to 40 %). Its own tests are test_pose_alignment.py;
    here what counts is how the objective uses what it returns."""
    correction = se3_from_rotation_translation(axis_angle_to_matrix(torch.tensor([[0.01, -0.02, 0.005]])),
                                               torch.tensor([[0.003, 0.002, -0.004]]))
    K = K.clone()
    K[:, :2, :2] *= 1.1
    return Alignment(correction @ initial.detach(), K)


# Gradient norms sum thousands of products: CPUs with other vector units differ by about 1e-4 (AVX2 against
# AVX-512); with the focal fitted and aligned, the backbone's gradient is 4 to 14 times the other scenarios' and
# 2.5e-3 apart.
GRADIENT_TOLERANCE = {"pose_alignment_focal": 1e-2}


def test_loss_terms_and_gradients_equal_the_recorded_values(tiny_encoder, plane_pair, monkeypatch):
    monkeypatch.setattr(PAIR_GEOMETRY, "align_pose_photometric", _fixed_alignment)
    actual = _all_values(tiny_encoder, plane_pair)
    if os.environ.get("GEOADAPT_RECORD_TERMS"):
        RECORDED.write_text(json.dumps(actual, indent=1, sort_keys=True) + "\n")
    recorded = json.loads(RECORDED.read_text())
    assert set(actual) == set(recorded)
    for scenario, expected in recorded.items():
        assert set(actual[scenario]) == set(expected), scenario
        for name, value in expected.items():
            tolerance = 1e-6 if not name.startswith("grad.") else GRADIENT_TOLERANCE.get(scenario, 1e-3)
            assert actual[scenario][name] == pytest.approx(value, rel=tolerance, abs=tolerance), (scenario, name)



@pytest.fixture
def recipe_terms(monkeypatch, plane_pair):
    """``(overrides) -> (loss, terms)``: the ``colonadapter_tiny`` recipe's objective, seeded, on a fixed batch."""
    monkeypatch.setenv("GEOADAPT_SYNTH_COLON_ROOT", "unused")
    batch = _snippet(plane_pair)

    def run(*overrides):
        section = geoadapt.load_recipe("colonadapter_tiny", list(overrides)).objective
        torch.manual_seed(1)
        objective = OBJECTIVES.get(section.name)(**section.options)
        torch.manual_seed(0)
        with torch.no_grad():
            return objective(batch, geoadapt.create_backbone("dust3r_tiny"), "main")

    return run


@pytest.fixture
def depth_prior_term():
    """A user's term, registered for one test: ``|log mean z - log target|`` of the centre frame's depth."""
    def depth_prior(geometry, *, target=1.0):
        depth = geometry.depth[geometry.snippet.centre]
        return (depth.mean().log() - torch.tensor(target).log()).abs(), {}

    OBJECTIVE_TERMS.add("test_depth_prior", depth_prior)
    yield
    OBJECTIVE_TERMS._entries.pop("test_depth_prior")


def test_a_recipe_drops_one_term_and_the_rest_stay_as_they_were(recipe_terms):
    loss, terms = recipe_terms()
    dropped_loss, dropped = recipe_terms("objective.terms.photometric_centre=null")
    assert "photometric_centre" not in dropped and "photometric_centre" in terms
    assert float(dropped_loss) == pytest.approx(float(loss) - 0.1 * float(terms["photometric_centre"]), abs=1e-6)
    assert {name: float(value) for name, value in dropped.items() if name != "total"} == pytest.approx(
        {name: float(value) for name, value in terms.items() if name not in ("total", "photometric_centre")})


def test_a_recipe_replaces_one_term_by_a_registered_one_with_its_weight_and_options(recipe_terms, depth_prior_term):
    loss, terms = recipe_terms()
    swapped_loss, swapped = recipe_terms("objective.terms.photometric_partner=null",
                                         "objective.terms.test_depth_prior.weight=0.5",
                                         "objective.terms.test_depth_prior.target=2.0")
    assert "photometric_partner" not in swapped and float(swapped["test_depth_prior"]) > 0
    expected = float(loss) - 0.1 * float(terms["photometric_partner"]) + 0.5 * float(swapped["test_depth_prior"])
    assert float(swapped_loss) == pytest.approx(expected, abs=1e-6)


def test_a_terms_entry_overrides_a_default_terms_weight_or_option(recipe_terms):
    _, terms = recipe_terms()
    reweighted_loss, reweighted = recipe_terms("objective.terms.geometry_pose.weight=3.0")
    assert float(reweighted_loss) == pytest.approx(float(terms["total"]) + 2.0 * float(terms["geometry_pose"]),
                                                   abs=1e-6)
    _, rebeta = recipe_terms("objective.terms.confidence_weighted.beta=0.5")
    assert float(rebeta["confidence_weighted"]) == pytest.approx(
        float(terms["confidence_weighted"]) - 0.3 * float(terms["log_confidence"]), abs=1e-6)


@pytest.mark.parametrize("terms, message", [
    ({"photometric_centr": None}, "Did you mean 'photometric_centre'"),
    ({"confidence_weighted": {"betta": 0.1}}, "'weight', 'beta'; got 'betta'"),
    ({"geometry_pose": {"weight": -1.0}}, "weight must be a number >= 0"),
    ({"focal_alignment": {}}, "needs a weight"),
    ({name: None for name in ColonAdapterConfig().default_terms()}, "keep at least one"),
])
def test_a_wrong_terms_entry_is_named(terms, message):
    with pytest.raises(ValueError, match=message):
        ColonAdapterConfig(terms=terms)
