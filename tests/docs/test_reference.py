"""docs/reference/ is current: the generated pages equal what docs/reference/generate.py writes from the code, and
independently of the generator, every recipe key, CLI option and public name is on its page."""

from __future__ import annotations

import argparse
import dataclasses
import re
import typing
from pathlib import Path

import pytest
from module_files import load_module_once

import geoadapt
from geoadapt.cli.main import build_parser
from geoadapt.recipe import schema as config

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "docs" / "reference"


@pytest.fixture(scope="module")
def generate():
    return load_module_once("geoadapt_docs_generate", REFERENCE / "generate.py")


@pytest.mark.parametrize("page", ["cli.md", "api.md", "recipes.md"])
def test_generated_page_is_current(generate, page):
    expected = {path.name: text for path, text in generate.pages().items()}[page]
    assert (REFERENCE / page).read_text() == expected, \
        f"docs/reference/{page} is out of date with the code: run python docs/reference/generate.py"


def _schema_paths(cls, prefix):
    """Every key of the schema dataclasses, walked here from the dataclasses themselves."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name == config._FLAT_OPTIONS.get(cls):
            continue
        yield f"{prefix}.{f.name}"
        inner = hints[f.name]
        if typing.get_origin(inner) is typing.Union:
            inner = next(a for a in typing.get_args(inner) if a is not type(None))
        if dataclasses.is_dataclass(inner):
            yield from _schema_paths(inner, f"{prefix}.{f.name}")


def test_every_schema_key_is_in_the_recipe_reference_and_no_other():
    text = (REFERENCE / "recipes.md").read_text()
    keys = {path for section, cls in config.SECTIONS.items() if section != "adapters"
            for path in _schema_paths(cls, section)}
    assert {"train.precision", "backbone.name", "train.schedule.warmup_steps"} <= keys
    table = text[text.index("recipe-keys:start"):text.index("recipe-keys:end")]
    documented = set(re.findall(r"^\| `([\w.]+)` \|", table, flags=re.M))
    assert documented == keys


def test_literal_choices_of_the_schema_are_in_the_reference():
    """A new allowed value (a `precision` mode, an optimiser) must show up in the key's row."""
    text = (REFERENCE / "recipes.md").read_text()
    for section, cls in config.SECTIONS.items():
        if section == "adapters":
            continue
        for key in _schema_paths(cls, section):
            tp = config.field_type(key.split("."))
            if typing.get_origin(tp) is typing.Literal:
                row = re.search(rf"^\| `{re.escape(key)}` \|.*$", text, flags=re.M).group(0)
                assert all(repr(choice) in row for choice in typing.get_args(tp)), (key, row)


def test_every_option_of_the_registered_objectives_and_adapters_is_in_the_reference():
    from geoadapt.plugins.objectives import ColonAdapterConfig

    text = (REFERENCE / "recipes.md").read_text()
    for f in dataclasses.fields(ColonAdapterConfig):
        assert f"`objective.{f.name}`" in text, f.name
    for name in ("rank", "alpha", "dropout", "targets", "layers"):
        assert f"`adapters.lora.{name}`" in text
    for name in ("layers", "encoder", "fusion", "encoder_weights"):
        assert f"`adapters.drm.{name}`" in text


def test_the_shipped_recipes_table_names_every_shipped_recipe():
    text = (REFERENCE / "recipes.md").read_text()
    table = text[text.index("## Shipped recipes"):text.index("## How a recipe is read")]
    assert set(re.findall(r"^\| `(\w+)` \|", table, flags=re.M)) == set(geoadapt.list_recipes())


def _parsers(parser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def test_every_command_and_option_is_in_the_cli_reference():
    text = (REFERENCE / "cli.md").read_text()
    parsers = list(_parsers(build_parser()))
    assert len(parsers) >= 8  # geoadapt, list, data (+2), train, eval, infer, demo
    for parser in parsers:
        if parser is parsers[0]:  # geoadapt's own options (--debug) come before the commands' sections
            section = text
        else:
            assert f"`{parser.prog}`" in text, parser.prog
            section = text[text.index(f"`{parser.prog}`"):]
        for action in parser._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert f"`{option}" in section, (parser.prog, option)


def test_every_public_name_is_in_the_api_reference():
    text = (REFERENCE / "api.md").read_text()
    for name in geoadapt.__all__:
        assert f"## `geoadapt.{name}`" in text, name


def test_the_generator_check_mode_reports_a_stale_page(generate, tmp_path, monkeypatch):
    for path in REFERENCE.glob("*.md"):
        (tmp_path / path.name).write_text(path.read_text())
    (tmp_path / "cli.md").write_text("stale\n")
    monkeypatch.setattr(generate, "HERE", tmp_path)
    assert generate.main(["--check"]) == 1
    assert generate.main([]) == 0 and generate.main(["--check"]) == 0
    assert (tmp_path / "cli.md").read_text() == (REFERENCE / "cli.md").read_text()
