"""VoxelCloud: one averaged point per occupied voxel, the same whether points arrive at once or in chunks, in one
partition or many, held in memory or streamed into a PLY."""

import numpy as np
import pytest

from geoadapt.infer.cloud import VoxelCloud
from geoadapt.infer.writers import read_ply


def test_points_in_one_voxel_are_averaged():
    cloud = VoxelCloud(1.0)
    cloud.add(np.array([[0.1, 0.1, 0.1], [0.3, 0.5, 0.9], [2.5, 0.0, 0.0]]),
              np.array([[0, 0, 0], [200, 100, 50], [10, 10, 10]], np.uint8))
    points, colours = cloud.result()
    order = np.argsort(points[:, 0])
    np.testing.assert_allclose(points[order], [[0.2, 0.3, 0.5], [2.5, 0, 0]], atol=1e-6)
    assert colours[order].tolist() == [[100, 50, 25], [10, 10, 10]]


def _sorted(points, colours):
    order = np.lexsort(points.T)
    return points[order], colours[order]


def test_chunks_and_partitions_do_not_change_the_cloud(tmp_path):
    tmp_path = tmp_path / "my_points_run"  # a folder whose name holds the partition files' suffix
    tmp_path.mkdir()
    rng = np.random.default_rng(0)
    points = rng.normal(size=(5000, 3))
    colours = rng.integers(0, 256, size=(5000, 3)).astype(np.uint8)
    at_once = VoxelCloud(0.3, partitions=1)
    at_once.add(points, colours)
    chunked = VoxelCloud(0.3, folder=tmp_path, partitions=16, buffer_points=700)
    for first in range(0, 5000, 400):
        chunked.add(points[first:first + 400], colours[first:first + 400])
        assert chunked.pending_count < 700            # what is held in memory stays below the buffer
    assert chunked.spilled >= 4200 and len(list(tmp_path.glob("voxel_cloud_*/*.bin"))) == 16
    expected, got = _sorted(*at_once.result()), _sorted(*chunked.result())
    np.testing.assert_allclose(got[0], expected[0], atol=1e-5)
    np.testing.assert_array_equal(got[1], expected[1])
    assert len(expected[0]) < 5000
    count = chunked.write_ply(tmp_path / "cloud.ply")
    written = _sorted(*read_ply(tmp_path / "cloud.ply"))
    assert count == len(expected[0])
    np.testing.assert_allclose(written[0], expected[0], atol=1e-5)
    np.testing.assert_array_equal(written[1], expected[1])
    chunked.close()
    assert not list(tmp_path.glob("voxel_cloud_*"))   # the partitions are removed


@pytest.mark.parametrize("voxel", [0.0, -1.0])
def test_bad_voxel(voxel):
    with pytest.raises(ValueError, match="voxel must be > 0"):
        VoxelCloud(voxel)


def test_a_cloud_wider_than_two_million_voxels_is_fused():
    """A long video's drift spread a 10,000-frame cloud over more than 2^21 voxels of an axis: no limit remains."""
    cloud = VoxelCloud(1e-9)
    far = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [-1.0, 5.0, 0]])
    cloud.add(far, np.array([[0, 0, 0], [10, 10, 10], [30, 30, 30], [5, 5, 5]], np.uint8))
    points, colours = cloud.result()
    assert len(points) == 3
    assert colours[np.argmax(points[:, 0])].tolist() == [20, 20, 20]
