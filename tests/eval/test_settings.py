"""EvalSettings: every field checked on construction, each error naming its field; evaluate takes it or its fields."""

import pytest

from geoadapt.eval import EvalSettings, evaluate
from geoadapt.eval.settings import settings_with
from geoadapt.registry import UnknownNameError


def test_defaults_and_all_protocols():
    settings = EvalSettings(image_size=[32, 48])
    assert settings.image_size == (32, 48)
    assert set(settings.protocols) >= {"depth", "pose", "pointmap", "intrinsics"}
    assert settings.clip_methods == ("chain", "global") and settings.align_options == {}
    assert EvalSettings(image_size=(32, 48), protocols="depth").protocols == ("depth",)


@pytest.mark.parametrize("field, value, message", [
    ("image_size", (32,), "image_size must be \\(h, w\\)"),
    ("image_size", (32, 0), "image_size must be \\(h, w\\)"),
    ("protocols", [], "protocols must name at least one protocol"),
    ("max_depth", 0.0, "max_depth must be in \\(0"),
    ("max_depth", float("nan"), "max_depth must be a finite number"),
    ("batch_size", 0, "batch_size must be in \\[1"),
    ("batch_size", 2.5, "batch_size must be a whole number"),
    ("num_workers", -1, "num_workers must be in \\[0"),
    ("clip_frames", True, "clip_frames must be a whole number"),
    ("clip_stride", 0, "clip_stride must be in \\[1"),
    ("framing_mode", "squash", "framing_mode must be one of 'crop', 'pad'"),
    ("pose_method", "icp", "pose_method must be one of 'procrustes'"),
    ("clip_methods", ["chain", "bundle"], "clip_methods must be one of 'chain', 'global', 'multiview'; got 'bundle'"),
    ("align_options", 300, "align_options must be a mapping"),
])
def test_each_bad_field_is_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        EvalSettings(**{"image_size": (32, 48), field: value})


def test_an_unknown_protocol_names_the_field_and_the_close_names():
    with pytest.raises(UnknownNameError, match="protocols: unknown protocol 'dept'. Did you mean 'depth'"):
        EvalSettings(image_size=(32, 48), protocols=["dept"])


def test_fields_replace_those_of_given_settings_and_unknown_ones_are_named():
    base = EvalSettings(image_size=(32, 48), protocols=["depth"])
    assert settings_with(base, {"batch_size": 2}).batch_size == 2 and base.batch_size == 4
    assert settings_with(None, {"image_size": (64, 64)}).image_size == (64, 64)
    with pytest.raises(TypeError, match="unknown evaluation setting\\(s\\) framing; EvalSettings has image_size"):
        evaluate(None, [], base, framing="pad")
    with pytest.raises(ValueError, match="batch_size must be in"):
        evaluate(None, [], base, batch_size=0)
