"""Evaluation: metrics (everything of :mod:`geoadapt.eval.metrics`), the protocols and the evaluation pass.

Protocols (docs/evaluation.md): :mod:`.depth_protocol`, :mod:`.pose_protocol`, :mod:`.pointmap_protocol`,
:mod:`.intrinsics_protocol`, run by :func:`evaluate`; the model comes from :func:`load_model`.
"""

from geoadapt.eval import metrics
from geoadapt.eval.metrics import *  # noqa: F401,F403 (re-exports exactly metrics.__all__)
from geoadapt.eval.evaluate import PROTOCOLS, dataset_frame_size, evaluate, open_eval_dataset
from geoadapt.eval.loading import LoadedModel, load_model
from geoadapt.eval.pair_pose import chain_pair_poses, relative_pose_from_pair

__all__ = list(metrics.__all__) + ["PROTOCOLS", "evaluate", "open_eval_dataset", "dataset_frame_size",
                                   "LoadedModel", "load_model",
                                   "relative_pose_from_pair", "chain_pair_poses"]
