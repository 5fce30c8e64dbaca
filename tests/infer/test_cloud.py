"""VoxelCloud: one averaged point per occupied voxel, the same whether points arrive at once or in chunks."""

import numpy as np
import pytest

from geoadapt.infer.cloud import VoxelCloud


def test_points_in_one_voxel_are_averaged():
    cloud = VoxelCloud(1.0)
    cloud.add(np.array([[0.1, 0.1, 0.1], [0.3, 0.5, 0.9], [2.5, 0.0, 0.0]]),
              np.array([[0, 0, 0], [200, 100, 50], [10, 10, 10]], np.uint8))
    points, colours = cloud.result()
    order = np.argsort(points[:, 0])
    np.testing.assert_allclose(points[order], [[0.2, 0.3, 0.5], [2.5, 0, 0]], atol=1e-6)
    assert colours[order].tolist() == [[100, 50, 25], [10, 10, 10]]


def test_chunked_merging_equals_one_merge():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(5000, 3))
    colours = rng.integers(0, 256, size=(5000, 3)).astype(np.uint8)
    at_once, chunked = VoxelCloud(0.3), VoxelCloud(0.3, merge_every=700)
    at_once.add(points, colours)
    for first in range(0, 5000, 400):
        chunked.add(points[first:first + 400], colours[first:first + 400])
    assert len(chunked.keys) > 0                      # merged several times before the result
    expected, got = at_once.result(), chunked.result()
    np.testing.assert_allclose(got[0], expected[0], atol=1e-5)
    np.testing.assert_array_equal(got[1], expected[1])
    assert len(expected[0]) < 5000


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
