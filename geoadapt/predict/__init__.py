"""Prediction shared by ``geoadapt eval`` and ``geoadapt infer``: frames to the model's input and back, pair and
multi-view passes, pair poses and the trajectories chained from them.

- :mod:`.framing`: uniform scale + centre crop / pad to the input size, intrinsics and maps back to the frame.
- :mod:`.pairs`: one pass on pairs (t, t'), reduced to view 0's points, depth, confidence, focal (and pose).
- :mod:`.pair_pose`: the relative pose of a pair (procrustes, pnp, model, matching).
- :mod:`.chaining`: consecutive pair poses chained into one trajectory with linked scales.
- :mod:`.windows`: a window of frames reconstructed at once (pair graph + global alignment, or one multi-view pass).
- :mod:`.trajectories`: a clip's trajectory by chaining, global alignment or one multi-view pass.
"""

from .chaining import chain_pair_poses, chain_records, chain_trajectory, pair_record, pair_scales
from .framing import FRAMING_MODES, Framing, fit_images, plan_framing
from .pair_pose import POSE_METHODS, relative_pose_from_pair, view1_depth
from .pairs import PairPrediction, predict_pairs, view0_depth
from .trajectories import TRAJECTORY_METHODS, global_trajectory, multiview_trajectory
from .windows import WindowSettings, both_order_views, predict_window

__all__ = ["FRAMING_MODES", "Framing", "fit_images", "plan_framing",
           "PairPrediction", "predict_pairs", "view0_depth",
           "POSE_METHODS", "relative_pose_from_pair", "view1_depth",
           "chain_pair_poses", "chain_records", "chain_trajectory", "pair_record", "pair_scales",
           "TRAJECTORY_METHODS", "global_trajectory", "multiview_trajectory",
           "WindowSettings", "both_order_views", "predict_window"]
