"""An encoder that starts from random weights instead of ImageNet is named once per run, with its recipe key."""

import logging

import geoadapt
from geoadapt.plugins import encoders
from geoadapt.plugins.affiliation.networks import PoseNet, PoseNetConfig
from geoadapt.plugins.affiliation.encoder import PairEncoderConfig


def test_each_random_encoder_is_named_once_with_its_recipe_key(caplog, monkeypatch):
    monkeypatch.setattr(encoders, "_warned", set())
    with caplog.at_level(logging.WARNING, logger="geoadapt.plugins.encoders"):
        for _ in range(2):  # training builds the model, restoring it builds it again: one warning each
            geoadapt.attach_drm(geoadapt.create_backbone("dust3r_tiny"), layers=2, encoder="test_resnet")
            PoseNet(PoseNetConfig(encoder=PairEncoderConfig(encoder="test_resnet")))
    messages = [record.getMessage() for record in caplog.records]
    assert len(messages) == 2
    assert "the DRM: the test_resnet encoder starts from random weights" in messages[0]
    assert "adapters[drm].encoder_weights" in messages[0]
    assert "the affiliation net PoseNet" in messages[1] and "objective.encoder_weights" in messages[1]
