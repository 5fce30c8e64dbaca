"""Inference on a user's frames or video: depth maps, confidences, intrinsics, poses and a fused point cloud.

:func:`run_inference` chains pair poses frame to frame (``geoadapt infer --align none``); :func:`reconstruct_video`
reconstructs a whole video window by window in bounded memory (``--align windowed`` / ``global``).
"""

from .pipeline import run_inference
from .video import VideoSettings, reconstruct_video
from ..predict import WindowSettings, predict_window  # re-exported: infer's window settings live in predict

__all__ = ["run_inference", "reconstruct_video", "VideoSettings", "WindowSettings", "predict_window"]
