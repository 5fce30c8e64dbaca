"""Evaluation: metrics (everything of :mod:`geoadapt.eval.metrics`), the protocols and the evaluation pass.

Protocols (docs/evaluation.md), each registered in :data:`geoadapt.registry.PROTOCOLS` by its own module:
:mod:`.depth_protocol`, :mod:`.pose_protocol`, :mod:`.pointmap_protocol`, :mod:`.intrinsics_protocol`; run by
:func:`evaluate` with :class:`EvalSettings`; the model comes from :func:`load_model`. The prediction they share
with ``geoadapt infer`` is :mod:`geoadapt.predict`.
"""

from geoadapt.eval import metrics
from geoadapt.eval.metrics import *  # noqa: F401,F403 (re-exports exactly metrics.__all__)
from geoadapt.eval import depth_protocol, intrinsics_protocol, pointmap_protocol, pose_protocol  # noqa: F401 (register)
from geoadapt.eval.evaluate import EvalContext, dataset_frame_size, evaluate, open_eval_dataset
from geoadapt.eval.loading import LoadedModel, load_model
from geoadapt.eval.protocol import PairBatch, Protocol
from geoadapt.eval.settings import EvalSettings
from geoadapt.predict import chain_pair_poses, relative_pose_from_pair
from geoadapt.registry import PROTOCOLS

__all__ = list(metrics.__all__) + ["PROTOCOLS", "Protocol", "PairBatch", "EvalSettings", "EvalContext", "evaluate",
                                   "open_eval_dataset", "dataset_frame_size", "LoadedModel", "load_model",
                                   "relative_pose_from_pair", "chain_pair_poses"]
