"""``benchmarks/docs_block.py``: ``--write-docs`` replaces one block of the benchmarks page, and the page has a block,
with its command and machine, for every script that writes one."""

import argparse
import re
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"

PAGE_TEXT = "intro\n<!-- BEGIN a -->\nold a\n<!-- END a -->\nmiddle\n<!-- BEGIN b -->\nold b\n<!-- END b -->\nend\n"


@pytest.fixture(scope="module")
def docs_block(load_benchmark):
    return load_benchmark("docs_block")


def test_replace_block_changes_only_the_named_block(docs_block):
    replaced = docs_block.replace_block(PAGE_TEXT, "b", "new b\n")
    assert replaced == PAGE_TEXT.replace("old b", "new b")
    assert docs_block.block_names(replaced) == ["a", "b"]


def test_a_missing_or_repeated_block_is_named_with_the_blocks_the_page_has(docs_block):
    with pytest.raises(ValueError, match=r"block 'c'.*its blocks: a, b"):
        docs_block.replace_block(PAGE_TEXT, "c", "x")
    with pytest.raises(ValueError, match="exactly one block 'a'"):
        docs_block.replace_block(PAGE_TEXT + PAGE_TEXT, "a", "x")


def test_the_body_keeps_tables_fences_other_lines_and_ends_with_command_and_machine(docs_block):
    body = docs_block.block_body("torch 2, 1 thread\n| x | y |\n|---|---|\n| 1 | 2 |\nbest 2\n", "python benchmarks/s.py",
                                 "a CPU")
    assert body == ("```text\ntorch 2, 1 thread\n```\n\n| x | y |\n|---|---|\n| 1 | 2 |\n\n```text\nbest 2\n```\n\n"
                    "Command: `python benchmarks/s.py`. Machine: a CPU.")


def test_the_command_leaves_out_the_flag_and_its_block_name(docs_block):
    argv = ["--size", "224", "--write-docs", "other", "--threads", "1", "--write-docs", "--write-docs=x"]
    assert docs_block.command_line("/repo/benchmarks/s.py", argv) == \
        "python benchmarks/s.py --size 224 --threads 1"


def test_the_flag_defaults_to_the_scripts_block_and_takes_another(docs_block):
    parser = argparse.ArgumentParser()
    docs_block.add_write_docs_argument(parser, "mine")
    assert parser.parse_args([]).write_docs is None
    assert parser.parse_args(["--write-docs"]).write_docs == "mine"
    assert parser.parse_args(["--write-docs", "other"]).write_docs == "other"


def test_written_to_docs_prints_and_writes_what_was_printed(docs_block, tmp_path, capsys):
    page = tmp_path / "page.md"
    page.write_text(PAGE_TEXT)
    with docs_block.written_to_docs("a", argv=["--n", "2"], script="s.py", page=page):
        print("| n |\n|---|\n| 2 |")
    assert capsys.readouterr().out == "| n |\n|---|\n| 2 |\n"
    text = page.read_text()
    block = text[text.index("<!-- BEGIN a -->"):text.index("<!-- END a -->")]
    assert "| 2 |" in block and "Command: `python benchmarks/s.py --n 2`. Machine: " in block
    assert "old a" not in text and "old b" in text


def test_written_to_docs_writes_nothing_when_the_run_fails_and_checks_the_block_first(docs_block, tmp_path):
    page = tmp_path / "page.md"
    page.write_text(PAGE_TEXT)
    with pytest.raises(RuntimeError):
        with docs_block.written_to_docs("a", argv=[], script="s.py", page=page):
            print("half a table")
            raise RuntimeError("stopped")
    assert page.read_text() == PAGE_TEXT
    ran = []
    with pytest.raises(ValueError, match="block 'c'"):
        with docs_block.written_to_docs("c", argv=[], script="s.py", page=page):
            ran.append(True)
    assert not ran


def scripts_default_blocks():
    """``{script: block}`` for every benchmark script that adds ``--write-docs``."""
    found = {}
    for path in sorted(BENCHMARKS.glob("*.py")):
        match = re.search(r'add_write_docs_argument\(parser, "([^"]+)"\)', path.read_text())
        if match:
            found[path.name] = match.group(1)
    return found


def test_every_script_that_writes_a_block_has_it_on_the_page(docs_block):
    defaults = scripts_default_blocks()
    assert len(defaults) >= 15 and defaults["colon_synth.py"] == "colon_synth"
    names = docs_block.block_names(docs_block.BENCHMARKS_PAGE.read_text())
    assert sorted(set(defaults.values()) - set(names)) == []
    assert len(names) == len(set(names))


def test_every_block_on_the_page_names_its_command_and_the_machine_of_its_figures(docs_block):
    text = docs_block.BENCHMARKS_PAGE.read_text()
    for name in docs_block.block_names(text):
        begin, end = docs_block.markers(name)
        block = text[text.index(begin):text.index(end)]
        assert "Command" in block, name
        assert "Machine:" in block or block.split("\n", 1)[1].startswith("Not measured yet."), name
