"""Synthetic data with exact ground truth: procedural colonoscopy and generic textured scenes."""

from .colon import ColonParams, ColonScene, SyntheticSequence, render_colon_sequence, sample_colon_params

__all__ = ["ColonParams", "ColonScene", "SyntheticSequence", "render_colon_sequence", "sample_colon_params"]
from .scenes import LAYOUTS, SceneParams, SyntheticSceneDataset, render_scene, sample_scene_params

__all__ += ["LAYOUTS", "SceneParams", "SyntheticSceneDataset", "render_scene", "sample_scene_params"]
