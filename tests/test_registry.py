import pytest

import geoadapt
from geoadapt.registry import BACKBONES, Registry, UnknownNameError


def test_register_and_get():
    registry = Registry("widget")

    @registry.register("alpha")
    def build_alpha():
        return "a"

    assert registry.get("alpha") is build_alpha
    assert "alpha" in registry and len(registry) == 1
    assert registry.names("al*") == ["alpha"] and registry.names("b*") == []


def test_unknown_name_lists_close_and_valid_names():
    registry = Registry("widget")
    registry.add("dust3r_tiny", object())
    registry.add("vggt_tiny", object())
    with pytest.raises(UnknownNameError) as error:
        registry.get("dust3r_tyni")
    message = str(error.value)
    assert "unknown widget 'dust3r_tyni'" in message
    assert "Did you mean 'dust3r_tiny'" in message
    assert "vggt_tiny" in message
    # Both KeyError and ValueError handlers catch it.
    assert isinstance(error.value, KeyError) and isinstance(error.value, ValueError)


def test_duplicate_registration_is_an_error_unless_override():
    registry = Registry("widget")
    registry.add("a", 1)
    with pytest.raises(ValueError, match="already registered"):
        registry.add("a", 2)
    registry.add("a", 2, override=True)
    assert registry.get("a") == 2


def test_create_backbone_unknown_name():
    with pytest.raises(UnknownNameError, match="unknown backbone"):
        geoadapt.create_backbone("no_such_backbone")


def test_public_api_is_small_and_explicit():
    assert len(geoadapt.__all__) <= 20
    for name in geoadapt.__all__:
        assert hasattr(geoadapt, name), name


def test_registry_instances_exist():
    assert BACKBONES.kind == "backbone"
