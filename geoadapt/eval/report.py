"""Evaluation results as a table (printed and Markdown) and as JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Tuple

from ..files import write_text_atomic

__all__ = ["summary_rows", "format_table", "write_report"]


def _flatten(prefix: str, metrics: Dict[str, Any]) -> List[Tuple[str, Any]]:
    rows = []
    for key, value in metrics.items():
        if isinstance(value, dict):
            rows += _flatten(f"{prefix}{key}/", value)
        else:
            rows.append((f"{prefix}{key}", value))
    return rows


def summary_rows(results: Dict[str, Any]) -> List[Tuple[str, str, Any]]:
    """``(protocol, metric, value)`` for every headline metric (per-sequence detail stays in the JSON)."""
    rows = []
    for protocol, result in results["protocols"].items():
        rows += [(protocol, metric, value) for metric, value in _flatten("", result["metrics"])]
        if protocol == "pose" and "clips" in result:
            rows += [(protocol, f"clip_{metric}", value) for metric, value in _flatten("", result["clips"]["metrics"])]
    return rows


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
    for protocol, result in results["protocols"].items():
        for key, value in result.get("settings", {}).items():
            header.append(f"- {protocol}.{key}: {value}")
        if protocol == "pose" and "clips" in result:
            clip_settings = result["clips"]["settings"]
            header.append(f"- pose clips: {clip_settings['num_frames']} frames, stride {clip_settings['stride']}, "
                          f"seeds {clip_settings['seeds']}")
            header += [f"- note: {note}" for note in result["clips"].get("notes", [])]
    write_text_atomic(markdown_path, "\n".join(header) + "\n\n" + format_table(results) + "\n")
    return {"json": json_path, "markdown": markdown_path}
