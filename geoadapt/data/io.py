"""File reading shared by the loaders: images through OpenCV, and cheap header checks run when a data set opens.

Every error is a ``DataFormatError`` naming the file (and line) at fault and what was expected.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import List, Sequence, Tuple, TypeVar, Union

import cv2
import numpy as np

__all__ = [
    "DataFormatError",
    "ImageHeader",
    "read_image_header",
    "check_image_header",
    "check_frame_files",
    "select_named",
    "read_rgb",
    "read_uint16",
    "read_float_rows",
]

PathLike = Union[str, Path]
Named = TypeVar("Named")


class DataFormatError(ValueError):
    """A data-set file that is missing, unreadable or not in the format its loader expects."""


class ImageHeader(Tuple[int, int, int, int]):
    """``(width, height, bits per sample, channels)`` read from a file header without decoding the pixels."""

    @property
    def width(self) -> int:
        return self[0]

    @property
    def height(self) -> int:
        return self[1]

    @property
    def bits(self) -> int:
        return self[2]

    @property
    def channels(self) -> int:
        return self[3]


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> samples per pixel (3 = palette index)


def _png_header(path: Path, data: bytes) -> ImageHeader:
    if len(data) < 26 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
        raise DataFormatError(f"{path}: not a PNG file (bad signature or missing IHDR chunk)")
    width, height, bits, colour = struct.unpack(">IIBB", data[16:26])
    if colour not in _PNG_CHANNELS:
        raise DataFormatError(f"{path}: PNG with unknown colour type {colour}")
    return ImageHeader((width, height, bits, _PNG_CHANNELS[colour]))


def _tiff_header(path: Path) -> ImageHeader:
    """Width, height, bits and samples per pixel from the first IFD, reading only the bytes it needs."""
    with open(path, "rb") as file:
        head = file.read(8)
        if head[:4] not in (b"II*\x00", b"MM\x00*"):
            raise DataFormatError(f"{path}: not a TIFF file (bad byte-order mark)")
        endian = "<" if head[:2] == b"II" else ">"
        try:
            (offset,) = struct.unpack(endian + "I", head[4:8])
            file.seek(offset)
            (count,) = struct.unpack(endian + "H", file.read(2))
            entries = file.read(12 * count)
            tags = {}
            for i in range(count):
                tag, kind, num = struct.unpack(endian + "HHI", entries[12 * i: 12 * i + 8])
                field = entries[12 * i + 8: 12 * i + 12]
                if kind == 3:  # SHORT: inline when it fits, else (BitsPerSample of RGB) at an offset
                    if num > 2:
                        file.seek(struct.unpack(endian + "I", field)[0])
                        field = file.read(2)
                    tags[tag] = struct.unpack(endian + "H", field[:2])[0]
                elif kind == 4:
                    tags[tag] = struct.unpack(endian + "I", field)[0]
        except struct.error:
            raise DataFormatError(f"{path}: truncated TIFF header") from None
    if 256 not in tags or 257 not in tags:
        raise DataFormatError(f"{path}: TIFF without image width/length tags")
    return ImageHeader((tags[256], tags[257], tags.get(258, 1), tags.get(277, 1)))


def read_image_header(path: PathLike) -> ImageHeader:
    """Width, height, bit depth and channel count of a PNG or TIFF file, from its header only."""
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f"{path}: file not found")
    suffix = path.suffix.lower()
    if suffix == ".png":
        with open(path, "rb") as file:
            return _png_header(path, file.read(33))
    if suffix in (".tif", ".tiff"):
        return _tiff_header(path)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)  # other formats (jpg): decode once
    if image is None:
        raise DataFormatError(f"{path}: unreadable image")
    bits = 16 if image.dtype == np.uint16 else 8
    return ImageHeader((image.shape[1], image.shape[0], bits, 1 if image.ndim == 2 else image.shape[2]))


def check_image_header(path: PathLike, *, bits: int, channels: Tuple[int, ...], what: str,
                       size: Tuple[int, int] = None) -> ImageHeader:
    """Raise DataFormatError unless ``path`` has ``bits`` per sample, one of ``channels`` and ``size`` (H, W)."""
    header = read_image_header(path)
    if header.bits != bits or header.channels not in channels:
        raise DataFormatError(f"{path}: {what} must be {bits}-bit with {' or '.join(map(str, channels))} channel(s), "
                              f"got {header.bits}-bit with {header.channels} channel(s)")
    if size is not None and (header.height, header.width) != tuple(size):
        raise DataFormatError(f"{path}: {what} is {header.height}x{header.width} (HxW), expected {size[0]}x{size[1]} "
                              "like the rest of the sequence")
    return header


def check_frame_files(images: Sequence[Path], depths: Sequence[Path], *, validate: str, image_what: str,
                      depth_what: str) -> Tuple[int, int]:
    """Check that every 8-bit RGB(A) image and 16-bit depth of a sequence has the first image's size; with
    ``validate="full"`` also decode each. Returns that size ``(H, W)``."""
    first = check_image_header(images[0], bits=8, channels=(3, 4), what=image_what)
    size = (first.height, first.width)
    for image, depth in zip(images, depths):
        check_image_header(image, bits=8, channels=(3, 4), what=image_what, size=size)
        check_image_header(depth, bits=16, channels=(1,), what=depth_what, size=size)
        if validate == "full":
            read_rgb(image)
            read_uint16(depth, depth_what)
    return size


def select_named(items: Sequence[Named], split: Union[str, Sequence[str]], *, root: PathLike, what: str,
                 only_all: str) -> List[Named]:
    """``items`` (anything with a ``.name``) for ``split``: ``"all"``, or a list of names, in ``items``' order.

    Raises:
        DataFormatError: a listed name is not among ``items`` (the message lists what is available).
        ValueError: ``split`` is another string; ``only_all`` says which splits there are.
    """
    if isinstance(split, str):
        if split != "all":
            raise ValueError(f"{only_all}, got {split!r}")
        return list(items)
    names = [item.name for item in items]
    missing = [name for name in split if name not in names]
    if missing:
        raise DataFormatError(f"{root}: {what} {missing} not found; available: {sorted(names)}")
    wanted = set(split)
    return [item for item in items if item.name in wanted]


def read_rgb(path: PathLike) -> np.ndarray:
    """An 8- or 16-bit colour (or grey) image as ``[H, W, 3]`` float32 RGB in [0, 1]; an alpha channel is dropped."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataFormatError(f"{path}: unreadable image (missing, truncated or not an image)")
    scale = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(image.dtype)
    if scale is None:
        raise DataFormatError(f"{path}: colour frames must be 8- or 16-bit, got dtype {image.dtype}")
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    else:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image.astype(np.float32) / scale


def read_uint16(path: PathLike, what: str = "depth map") -> np.ndarray:
    """A single-channel 16-bit image as ``[H, W]`` uint16; anything else raises naming the file."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataFormatError(f"{path}: unreadable {what} (missing, truncated or not an image)")
    if image.dtype != np.uint16 or image.ndim != 2:
        shape = "x".join(map(str, image.shape))
        raise DataFormatError(f"{path}: {what} must be single-channel uint16, got {image.dtype} of shape {shape}")
    return image


def read_float_rows(path: PathLike, columns: int, *, separator: str = None, what: str = "pose") -> np.ndarray:
    """A text file of ``columns`` numbers per line as ``[N, columns]`` float64; blank lines are ignored.

    Raises:
        DataFormatError: naming the file and line with the wrong count of values or a non-finite value.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f"{path}: {what} file not found")
    rows: List[List[float]] = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        fields = [f for f in (line.split(separator) if separator else line.split()) if f.strip()]
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise DataFormatError(f"{path}, line {number}: {what} values must be numbers, got {line.strip()!r}") \
                from None
        if len(values) != columns:
            raise DataFormatError(f"{path}, line {number}: expected {columns} {what} values, got {len(values)} "
                                  f"({line.strip()!r})")
        if not np.all(np.isfinite(values)):
            raise DataFormatError(f"{path}, line {number}: non-finite {what} value in {line.strip()!r}")
        rows.append(values)
    return np.array(rows, dtype=np.float64).reshape(-1, columns)
