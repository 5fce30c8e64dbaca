"""The MASt3R golden case ``golden_mast3r_tiny`` (tests/reference/mast3r): meta, procedural weights, data."""

import functools
import json
from pathlib import Path

from safetensors.torch import load_file

from geoadapt.backbones.dust3r import parse_constructor_string, procedural_state_dict
from geoadapt.backbones.mast3r import Mast3rConfig

REFERENCE = Path(__file__).resolve().parents[2] / "reference" / "mast3r"
KEYS = REFERENCE / "keys_MASt3R_ViTLarge_BaseDecoder_512_catmlpdpt_metric.json"


@functools.lru_cache(maxsize=None)
def load_case():
    """``(meta, constructor kwargs, weights, inputs, outputs)``; the 48 M procedural weights are made once."""
    meta = json.loads((REFERENCE / "golden_mast3r_tiny.meta.json").read_text())
    manifest = meta["state_dict_manifest"]
    weights = procedural_state_dict({e["key"]: e["shape"] for e in manifest}, meta["weights"]["salt"],
                                    {e["key"]: e["alias_of"] for e in manifest if e["alias_of"]})
    kwargs = parse_constructor_string(meta["model_string"], "golden model string", Mast3rConfig)
    inputs = load_file(str(REFERENCE / "golden_mast3r_tiny.inputs.safetensors"))
    outputs = load_file(str(REFERENCE / "golden_mast3r_tiny.outputs.safetensors"))
    return meta, kwargs, weights, inputs, outputs
