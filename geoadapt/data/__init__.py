"""Data: synthetic generators, the real data sets' loaders and snippet sampling.

Every data set is a ``DatasetSpec`` in ``geoadapt.registry.DATASETS`` (units, depth caps, splits):
``DATASETS.get("simcol3d").open(root, split="test", offsets=(-1, 0, 1), size=(224, 224))`` returns a torch
Dataset of sample dicts (see ``geoadapt.data.snippets`` and docs/architecture.md, "Data").
"""

from .io import DataFormatError
from .sequence import FrameSequence
from .simcol import read_simcol, write_simcol_sequence
from .snippets import SnippetDataset
from .spec import DatasetSpec, register_dataset
from .transforms import crop_snippet, fit_snippet, hflip_snippet, resize_snippet

register_dataset(DatasetSpec(
    name="simcol3d", reader=read_simcol, units="mm", depth_range=(0.0, 200.0), eval_depth_cap=150.0,
    splits=("all", "train", "test", "train_s5_s15", "test_s5_s15"), has_depth=True, has_poses=True,
    description="SimCol3D synthetic colonoscopy (Unity poses converted with F P F; depth v/65280*200 mm)"))

__all__ = [
    "DataFormatError",
    "DatasetSpec",
    "FrameSequence",
    "SnippetDataset",
    "crop_snippet",
    "fit_snippet",
    "hflip_snippet",
    "read_simcol",
    "register_dataset",
    "resize_snippet",
    "write_simcol_sequence",
]
