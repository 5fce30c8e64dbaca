"""The affiliation module (training only): optical-flow, appearance and pose networks, registered in NETWORKS."""

from .encoder import PairEncoder, PairEncoderConfig
from .networks import AppearanceNet, AppearanceNetConfig, FlowNet, FlowNetConfig, PoseNet, PoseNetConfig

__all__ = [
    "PairEncoder",
    "PairEncoderConfig",
    "FlowNet",
    "FlowNetConfig",
    "AppearanceNet",
    "AppearanceNetConfig",
    "PoseNet",
    "PoseNetConfig",
]
