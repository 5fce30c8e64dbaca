import subprocess
import sys

from geoadapt.cli.main import main


def test_help_lists_commands(capsys):
    assert main([]) == 0
    assert "list" in capsys.readouterr().out


def test_list_shows_every_kind(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for kind in ("backbones", "adapters", "losses", "objectives", "objective_terms", "networks", "datasets",
                 "protocols", "recipes"):
        assert f"{kind} (" in out
    assert "colonadapter" in out
    assert main(["list", "protocols"]) == 0
    assert capsys.readouterr().out.split() == ["protocols", "(4):", "depth", "intrinsics", "pointmap", "pose"]


def test_list_finds_every_registry_with_no_edit(monkeypatch, capsys):
    from geoadapt import registry

    widgets = registry.Registry("widget")
    widgets.add("gear", object())
    monkeypatch.setattr(registry, "WIDGETS", widgets, raising=False)
    assert main(["list", "widgets"]) == 0
    assert capsys.readouterr().out.split() == ["widgets", "(1):", "gear"]


def test_list_objectives_shows_the_objectives_and_not_the_loss_terms(capsys):
    assert main(["list", "objectives"]) == 0
    out = capsys.readouterr().out
    assert "objectives (" in out and "  colonadapter\n" in out and "  conf_regr3d\n" in out
    assert "geometry_consistency" not in out


def test_console_script_installed():
    result = subprocess.run([sys.executable, "-m", "geoadapt.cli.main", "list", "recipes"], capture_output=True,
                            text=True)
    assert result.returncode == 0 and "colonadapter" in result.stdout
