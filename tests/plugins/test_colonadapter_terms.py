"""The ColonAdapter objective's loss and every logged term on a fixed tiny batch, against values recorded before its
terms became registered functions (``colonadapter_terms.json``); and swapping or dropping a term by recipe.

Rewrite the recorded values only for an intended change of the objective: ``GEOADAPT_RECORD_TERMS=1 pytest`` this
file.
"""

import json
import os
from pathlib import Path

import pytest
import torch

import geoadapt
from geoadapt.plugins.losses import ColonAdapterObjective

RECORDED = Path(__file__).with_name("colonadapter_terms.json")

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
    values = {"loss": float(loss), **{f"term.{name}": float(value.detach()) for name, value in terms.items()}}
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


def test_loss_terms_and_gradients_equal_the_recorded_values(tiny_encoder, plane_pair):
    actual = _all_values(tiny_encoder, plane_pair)
    if os.environ.get("GEOADAPT_RECORD_TERMS"):
        RECORDED.write_text(json.dumps(actual, indent=1, sort_keys=True) + "\n")
    recorded = json.loads(RECORDED.read_text())
    assert set(actual) == set(recorded)
    for scenario, expected in recorded.items():
        assert set(actual[scenario]) == set(expected), scenario
        for name, value in expected.items():
            tolerance = 1e-5 if name.startswith("grad.") else 1e-6
            assert actual[scenario][name] == pytest.approx(value, rel=tolerance, abs=tolerance), (scenario, name)
