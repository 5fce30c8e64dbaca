"""Data: synthetic generators, the real data sets' loaders and snippet sampling.

Every data set is a ``DatasetSpec`` in ``geoadapt.registry.DATASETS`` (units, depth caps, splits):
``DATASETS.get("simcol3d").open(root, split="test", offsets=(-1, 0, 1), size=(224, 224))`` returns a torch
Dataset of sample dicts (see ``geoadapt.data.snippets`` and docs/explanation/architecture.md, "Data").
"""

from .c3vd import read_c3vd
from .cameras import C3VD_CAMERA, KannalaBrandtCamera, OmnidirectionalCamera
from .io import DataFormatError
from .scenes_io import read_synthetic_scenes, write_scene
from .sequence import FrameSequence
from .simcol import read_simcol, write_simcol_sequence
from .snippets import SnippetDataset
from .spec import DatasetSpec, register_dataset
from .transforms import crop_snippet, fit_snippet, fitted_size, hflip_snippet, resize_snippet
from .video import read_endomapper_calibration, read_frames

register_dataset(DatasetSpec(
    name="simcol3d", reader=read_simcol, units="mm", depth_range=(0.0, 200.0), eval_depth_cap=150.0,
    splits=("all", "train", "test", "train_s5_s15", "test_s5_s15"), has_depth=True, has_poses=True,
    description="SimCol3D synthetic colonoscopy (Unity poses converted with F P F; depth v/65280*200 mm)"))
register_dataset(DatasetSpec(
    name="c3vd", reader=read_c3vd, units="mm", depth_range=(0.0, 100.0), eval_depth_cap=100.0,
    has_depth=True, has_poses=True,
    description="C3VD phantom colonoscopy (depth v/65535*100 mm; Scaramuzza camera, undistort=True for pinhole)"))
register_dataset(DatasetSpec(
    name="frames", reader=read_frames, units="unknown", has_depth=False, has_poses=False,
    description="frame folders or videos without ground truth (EndoMapper; optional Kannala-Brandt calibration)"))
register_dataset(DatasetSpec(
    name="synthetic_scenes", reader=read_synthetic_scenes, units="mm", depth_range=(0.0, 65535 * 0.25),
    eval_depth_cap=None, has_depth=True, has_poses=True,
    description="generic textured scenes written by `geoadapt data synth-scenes` (views of one scene = a sequence)"))

__all__ = [
    "C3VD_CAMERA",
    "DataFormatError",
    "DatasetSpec",
    "FrameSequence",
    "KannalaBrandtCamera",
    "OmnidirectionalCamera",
    "SnippetDataset",
    "crop_snippet",
    "fit_snippet",
    "fitted_size",
    "hflip_snippet",
    "read_c3vd",
    "read_endomapper_calibration",
    "read_frames",
    "read_simcol",
    "read_synthetic_scenes",
    "register_dataset",
    "resize_snippet",
    "write_scene",
    "write_simcol_sequence",
]
