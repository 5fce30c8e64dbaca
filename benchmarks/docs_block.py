"""``--write-docs``: a benchmark puts what it printed into its block of docs/benchmarks.md, beside its command and the
machine, so that every figure on that page is one a script wrote.

A block is the text between ``<!-- BEGIN name -->`` and ``<!-- END name -->`` on the page. A script adds the flag
with :func:`add_write_docs_argument` and runs its measurement inside :func:`written_to_docs`::

    parser = argparse.ArgumentParser()
    add_write_docs_argument(parser, "gemm_ceiling")
    args = parser.parse_args()
    with written_to_docs(args.write_docs):
        print("| layer | GFLOP/s |")    # printed as usual, and kept for the block

``--write-docs`` alone writes the script's own block; ``--write-docs NAME`` another one of the page (a script whose
configurations have several tables there).
"""

from __future__ import annotations

import contextlib
import io
import os
import platform
import shlex
import sys
from pathlib import Path
from typing import Iterator, List, Optional, Sequence

import torch

BENCHMARKS_PAGE = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
WRITE_DOCS_FLAG = "--write-docs"


def markers(name: str) -> tuple:
    """The ``(begin, end)`` lines of block ``name``."""
    return f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"


def block_names(text: str) -> List[str]:
    """The names of the blocks of ``text``, in page order."""
    return [line[len("<!-- BEGIN "):-len(" -->")] for line in text.splitlines()
            if line.startswith("<!-- BEGIN ") and line.endswith(" -->")]


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the lines between block ``name``'s markers replaced by ``body``."""
    begin, end = markers(name)
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"the page needs exactly one block {name!r}: a line {begin} before a line {end} "
                         f"(its blocks: {', '.join(block_names(text)) or 'none'})")
    start, stop = text.index(begin) + len(begin), text.index(end)
    return text[:start] + "\n" + body.strip("\n") + "\n" + text[stop:]


def machine_description() -> str:
    """The CPU model and cores, the GPU if one is used, and torch's version: what the figures depend on."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        names = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                 if line.startswith("model name")]
        cpu = names[0] if names else cpu
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return f"{cpu}, {os.cpu_count()} cores, {gpu}, torch {torch.__version__}"


def command_line(script: str, argv: Sequence[str]) -> str:
    """``python benchmarks/<script> <argv>`` without the ``--write-docs`` flag and its block name."""
    kept: List[str] = []
    skip_name = False
    for argument in argv:
        if skip_name and not argument.startswith("-"):
            skip_name = False
            continue
        skip_name = argument == WRITE_DOCS_FLAG
        if not skip_name and not argument.startswith(WRITE_DOCS_FLAG + "="):
            kept.append(argument)
    return shlex.join(["python", f"benchmarks/{Path(script).name}", *kept])


def block_body(output: str, command: str, machine: str) -> str:
    """What a run writes into its block: its Markdown tables as they are and its other lines in text fences (they
    are aligned for a terminal), then the command and the machine."""
    parts: List[List[str]] = []
    for line in output.strip("\n").splitlines():
        is_table = line.startswith("|")
        if not parts or (parts[-1][0].startswith("|")) != is_table:
            parts.append([])
        parts[-1].append(line)
    shown = ["\n".join(part) if part[0].startswith("|") else "```text\n" + "\n".join(part) + "\n```"
             for part in parts if any(line.strip() for line in part)]
    return "\n\n".join([*shown, f"Command: `{command}`. Machine: {machine}."])


def write_block(name: str, output: str, argv: Sequence[str], script: str, page: Path = BENCHMARKS_PAGE) -> None:
    """Replace block ``name`` of ``page`` with ``output``, the command and this machine."""
    body = block_body(output, command_line(script, argv), machine_description())
    page.write_text(replace_block(page.read_text(), name, body))


def add_write_docs_argument(parser, block: str) -> None:
    """Add ``--write-docs [BLOCK]`` (default block: ``block``) to an ``argparse`` parser."""
    parser.add_argument(WRITE_DOCS_FLAG, nargs="?", const=block, default=None, metavar="BLOCK",
                        help=f"also write what this run prints into block BLOCK (default {block}) of "
                             f"docs/benchmarks.md, with the command and the machine")


class _Tee(io.TextIOBase):
    """A text stream that writes to the terminal and keeps a copy."""

    def __init__(self, terminal) -> None:
        self.terminal, self.copy = terminal, io.StringIO()

    def write(self, text: str) -> int:
        self.copy.write(text)
        return self.terminal.write(text)

    def flush(self) -> None:
        self.terminal.flush()


@contextlib.contextmanager
def written_to_docs(block: Optional[str], argv: Optional[Sequence[str]] = None, script: Optional[str] = None,
                    page: Path = BENCHMARKS_PAGE) -> Iterator[None]:
    """Print as usual; when ``block`` is given and the body finishes, write what it printed into that block."""
    if block is None:
        yield
        return
    argv = sys.argv[1:] if argv is None else argv
    script = sys.argv[0] if script is None else script
    replace_block(page.read_text(), block, "")  # a missing block fails before the measurement, not after it
    terminal, tee = sys.stdout, _Tee(sys.stdout)
    sys.stdout = tee
    try:
        yield
    finally:
        sys.stdout = terminal
    write_block(block, tee.copy.getvalue(), argv, script, page)
