"""``geoadapt data``: synthetic data written in the SimCol3D layout reads back with the simcol3d loader."""

import json

import numpy as np
import pytest

from geoadapt.cli.main import main
from geoadapt.data.synthetic import render_colon_sequence
from geoadapt.registry import DATASETS


def test_synth_colon_round_trips_through_the_simcol_loader(tmp_path):
    assert main(["data", "synth-colon", str(tmp_path), "--sequences", "2", "--frames", "3", "--size", "16",
                 "--seed", "5"]) == 0
    assert (tmp_path / "SyntheticColon_2" / "Frames_S2" / "Depth_0002.png").is_file()
    sequences = DATASETS.get("simcol3d").sequences(tmp_path)
    assert [s.name for s in sequences] == ["S1", "S2"]
    params = json.loads((tmp_path / "SyntheticColon_2" / "params_S2.json").read_text())
    assert params["seed"] == 6  # sequence i is seed + i
    again = render_colon_sequence(6, 3, 16, 16)  # reproducible from the seed alone
    np.testing.assert_allclose(sequences[1].world_from_cam, again.world_from_cam, atol=1e-9)
    np.testing.assert_allclose(sequences[1].K[0], again.K[0], atol=1e-9)
    _, depth = sequences[1].load(2)
    np.testing.assert_allclose(depth, np.minimum(again.depth[2], 200.0), atol=200 / 65280)


def test_synth_scenes_writes_readable_scenes(tmp_path):
    assert main(["data", "synth-scenes", str(tmp_path), "--scenes", "2", "--size", "16"]) == 0
    dataset = DATASETS.get("synthetic_scenes").open(tmp_path, offsets=(0, 1))
    assert len(dataset) == 2 and dataset[1]["images"].shape == (2, 3, 16, 16)
    wide = tmp_path / "wide"
    assert main(["data", "synth-scenes", str(wide), "--scenes", "1", "--size", "16", "--baseline", "0.2", "0.8"]) == 0
    baselines = [json.loads((folder / "scene_00000" / "scene.json").read_text())["params"]["baseline"]
                 for folder in (tmp_path, wide)]
    assert baselines[1] == pytest.approx(2 * baselines[0])
    with pytest.raises(SystemExit, match="--baseline"):
        main(["data", "synth-scenes", str(wide), "--scenes", "1", "--baseline", "0.8", "0.2"])


def test_synth_scenes_draws_the_layouts_asked_for(tmp_path):
    assert main(["data", "synth-scenes", str(tmp_path), "--scenes", "12", "--size", "8",
                 "--layouts", "corridor", "tunnel"]) == 0
    layouts = {json.loads(path.read_text())["params"]["layout"] for path in tmp_path.glob("scene_*/scene.json")}
    assert layouts == {"corridor", "tunnel"}
    with pytest.raises(SystemExit, match="unknown --layouts \\['cave'\\]"):
        main(["data", "synth-scenes", str(tmp_path / "bad"), "--layouts", "room", "cave"])


def test_synth_scenes_with_several_jobs_writes_the_same_files(tmp_path):
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    assert main(["data", "synth-scenes", str(serial), "--scenes", "3", "--size", "16", "--seed", "7"]) == 0
    assert main(["data", "synth-scenes", str(parallel), "--scenes", "3", "--size", "16", "--seed", "7",
                 "--jobs", "2"]) == 0
    names = sorted(path.relative_to(serial) for path in serial.rglob("*") if path.is_file())
    assert names == sorted(path.relative_to(parallel) for path in parallel.rglob("*") if path.is_file())
    assert len(names) == 3 * 5  # scene.json and a colour and a depth image per view
    for name in names:
        assert (serial / name).read_bytes() == (parallel / name).read_bytes(), name
