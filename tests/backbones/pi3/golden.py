"""The π³ golden case ``golden_pi3_tiny`` (tests/reference/pi3), read once per test run."""

import functools
import json
from pathlib import Path

from safetensors.torch import load_file

REFERENCE = Path(__file__).resolve().parents[2] / "reference" / "pi3"
WEIGHTS = REFERENCE / "golden_pi3_tiny.weights.safetensors"
OUTPUT_KEYS = ("points", "local_points", "conf", "camera_poses")


@functools.lru_cache(maxsize=None)
def load_case():
    """``(meta, inputs, outputs)`` of the golden case."""
    meta = json.loads((REFERENCE / "golden_pi3_tiny.meta.json").read_text())
    inputs = load_file(str(REFERENCE / "golden_pi3_tiny.inputs.safetensors"))
    outputs = load_file(str(REFERENCE / "golden_pi3_tiny.outputs.safetensors"))
    return meta, inputs, outputs
