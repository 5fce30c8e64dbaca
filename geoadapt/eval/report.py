"""Evaluation results as a table (printed and Markdown) and as JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Tuple

from ..files import write_text_atomic
from ..registry import PROTOCOLS
from .protocol import Protocol

__all__ = ["summary_rows", "format_table", "write_report"]


def _protocol_class(name: str):
    """The registered protocol of a result (the base class for a name registered no more, e.g. a test's)."""
    return PROTOCOLS.get(name) if name in PROTOCOLS else Protocol


def summary_rows(results: Dict[str, Any]) -> List[Tuple[str, str, Any]]:
    """``(protocol, metric, value)`` for every headline metric (per-sequence detail stays in the JSON)."""
    return [(name, metric, value) for name, result in results["protocols"].items()
            for metric, value in _protocol_class(name).summary_rows(result)]


def _value(value: Any) -> str:
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def format_table(results: Dict[str, Any]) -> str:
    """A Markdown table of :func:`summary_rows`."""
    lines = ["| protocol | metric | value |", "|---|---|---|"]
    lines += [f"| {protocol} | {metric} | {_value(value)} |" for protocol, metric, value in summary_rows(results)]
    return "\n".join(lines)


def write_report(results: Dict[str, Any], out_dir: Path, title: str = "geoadapt eval") -> Dict[str, Path]:
    """Write ``results.json`` and ``results.md`` (header with the settings and notes, then the table), each whole
    or not at all (a full disk leaves the earlier file, never an empty one)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path, markdown_path = out_dir / "results.json", out_dir / "results.md"
    write_text_atomic(json_path, json.dumps(results, indent=2, default=str))
    header = [f"# {title}", ""]
    for key, value in results.get("settings", {}).items():
        header.append(f"- {key}: {value}")
    for name, result in results["protocols"].items():
        header += _protocol_class(name).report_lines(name, result)
    write_text_atomic(markdown_path, "\n".join(header) + "\n\n" + format_table(results) + "\n")
    return {"json": json_path, "markdown": markdown_path}
