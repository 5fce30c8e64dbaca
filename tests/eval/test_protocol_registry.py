"""A protocol joins ``geoadapt eval`` by registering itself: evaluate, the report, the CLI and ``all`` find it."""

import json
from collections import Counter

import pytest

from geoadapt.cli.main import main
from geoadapt.eval import EvalSettings, Protocol, evaluate, open_eval_dataset
from geoadapt.eval.report import format_table, summary_rows
from geoadapt.registry import PROTOCOLS


@pytest.fixture
def frame_count():
    """A toy protocol, registered for the test only: it counts the frames t it is shown, per sequence."""

    @PROTOCOLS.register("frame_count")
    class FrameCount(Protocol):
        def __init__(self):
            self.counts = Counter()

        def update(self, prediction, batch):
            assert prediction.depth.shape[0] == len(batch.sequence)
            self.counts.update(batch.sequence)

        def result(self):
            return {"metrics": {"num_images": sum(self.counts.values())}, "per_sequence": dict(self.counts),
                    "settings": {"counted": "frames t"}}

    yield FrameCount
    PROTOCOLS.remove("frame_count")


@pytest.fixture(scope="module")
def dataset(toy_scene):
    return open_eval_dataset("toy_plane", "unused", frames=6, size=(32, 48))


def test_a_registered_protocol_runs_through_evaluate(frame_count, dataset, oracle_factory):
    results = evaluate(oracle_factory(dataset), dataset, protocols=["frame_count"], image_size=(32, 48),
                       progress=False)
    assert results["protocols"] == {"frame_count": {"metrics": {"num_images": 10},
                                                    "per_sequence": {"plane0": 5, "plane1": 5},
                                                    "settings": {"counted": "frames t"}}}
    assert summary_rows(results) == [("frame_count", "num_images", 10)]
    assert "| frame_count | num_images | 10 |" in format_table(results)


def test_all_includes_a_registered_protocol_and_leaves_it_once_removed(frame_count):
    assert "frame_count" in EvalSettings(image_size=(32, 48)).protocols
    PROTOCOLS.remove("frame_count")
    assert "frame_count" not in EvalSettings(image_size=(32, 48)).protocols
    PROTOCOLS.add("frame_count", frame_count)     # the fixture removes it again


def test_the_command_line_offers_a_registered_protocol(frame_count, tmp_path, toy_scene):
    out = tmp_path / "report"
    with pytest.warns(UserWarning, match="randomly initialised"):
        status = main(["eval", "--backbone", "dust3r_tiny", "--size", "64", "--data", f"toy_plane:{tmp_path}",
                       "--protocol", "frame_count", "--out", str(out), "--no-progress", "--device", "cpu"])
    assert status == 0
    results = json.loads((out / "results.json").read_text())
    assert list(results["protocols"]) == ["frame_count"]
    assert results["protocols"]["frame_count"]["metrics"]["num_images"] == 2 * 7
    assert "- frame_count.counted: frames t" in (out / "results.md").read_text()


def test_a_protocol_needing_absent_ground_truth_is_named_before_any_work(frame_count, dataset, oracle_factory):
    frame_count.requires = ("normals",)
    with pytest.raises(ValueError, match="protocol 'frame_count' needs ground-truth normals"):
        evaluate(oracle_factory(dataset), dataset, protocols=["frame_count"], image_size=(32, 48), progress=False)
