"""Inference on a user's frames or video: depth maps, confidences, intrinsics, poses and a fused point cloud."""
