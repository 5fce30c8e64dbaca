"""Header checks without decoding, and errors that name the file and line."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from geoadapt.data.io import (DataFormatError, check_frame_files, check_image_header, read_float_rows,
                              read_image_header, read_rgb, select_named)


def test_png_and_tiff_headers(tmp_path):
    cases = {"a.png": np.zeros((5, 7, 3), np.uint8), "b.png": np.zeros((5, 7), np.uint16),
             "c.png": np.zeros((5, 7, 4), np.uint8), "d.tiff": np.zeros((5, 7), np.uint16),
             "e.tiff": np.zeros((5, 7), np.float32)}
    expected = {"a.png": (7, 5, 8, 3), "b.png": (7, 5, 16, 1), "c.png": (7, 5, 8, 4), "d.tiff": (7, 5, 16, 1),
                "e.tiff": (7, 5, 32, 1)}
    for name, array in cases.items():
        cv2.imwrite(str(tmp_path / name), array)
        assert tuple(read_image_header(tmp_path / name)) == expected[name]
    with pytest.raises(DataFormatError, match="b.png: depth must be 8-bit"):
        check_image_header(tmp_path / "b.png", bits=8, channels=(1,), what="depth")
    with pytest.raises(DataFormatError, match="expected 6x7"):
        check_image_header(tmp_path / "a.png", bits=8, channels=(3,), what="frame", size=(6, 7))
    with pytest.raises(DataFormatError, match="missing.png: file not found"):
        read_image_header(tmp_path / "missing.png")


def test_rgba_and_16_bit_frames_become_rgb_in_unit_range(tmp_path):
    bgra = np.zeros((2, 2, 4), np.uint8)
    bgra[..., 0], bgra[..., 3] = 255, 128  # blue, half transparent
    cv2.imwrite(str(tmp_path / "x.png"), bgra)
    assert read_rgb(tmp_path / "x.png")[0, 0].tolist() == [0.0, 0.0, 1.0]
    cv2.imwrite(str(tmp_path / "y.png"), np.full((2, 2, 3), 65535, np.uint16))
    assert read_rgb(tmp_path / "y.png").max() == 1.0


def test_text_rows_name_file_and_line(tmp_path):
    path = tmp_path / "p.txt"
    path.write_text("1 2 3\n\n4 5\n")
    with pytest.raises(DataFormatError, match=r"p.txt, line 3: expected 3 position values, got 2"):
        read_float_rows(path, 3, what="position")
    path.write_text("1 2 x\n")
    with pytest.raises(DataFormatError, match="line 1: position values must be numbers"):
        read_float_rows(path, 3, what="position")
    path.write_text("1,2,3\n4,5,6\n")
    assert read_float_rows(path, 3, separator=",").tolist() == [[1, 2, 3], [4, 5, 6]]


def test_select_named_keeps_the_order_and_names_what_is_missing():
    items = [Path("/d/S3"), Path("/d/S1"), Path("/d/S2")]
    assert select_named(items, "all", root="/d", what="sequences", only_all="x") == items
    assert select_named(items, ["S2", "S3"], root="/d", what="sequences", only_all="x") == [items[0], items[2]]
    with pytest.raises(DataFormatError, match=r"/d: sequences \['S9'\] not found; available: \['S1', 'S2', 'S3'\]"):
        select_named(items, ["S1", "S9"], root="/d", what="sequences", only_all="x")
    with pytest.raises(ValueError, match="only 'all', got 'train'"):
        select_named(items, "train", root="/d", what="sequences", only_all="only 'all'")


def test_check_frame_files_returns_the_size_and_refuses_a_mismatch(tmp_path):
    for name, array in {"a.png": np.zeros((5, 7, 3), np.uint8), "a_d.png": np.zeros((5, 7), np.uint16),
                        "b.png": np.zeros((5, 7, 3), np.uint8), "b_d.png": np.zeros((6, 7), np.uint16)}.items():
        cv2.imwrite(str(tmp_path / name), array)
    images, depths = [tmp_path / "a.png", tmp_path / "b.png"], [tmp_path / "a_d.png", tmp_path / "b_d.png"]
    assert check_frame_files(images[:1], depths[:1], validate="full", image_what="frame", depth_what="depth") == (5, 7)
    with pytest.raises(DataFormatError, match=r"b_d.png: depth is 6x7 \(HxW\), expected 5x7"):
        check_frame_files(images, depths, validate="headers", image_what="frame", depth_what="depth")
