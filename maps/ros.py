"""ROS map_server maps: a YAML file and its PGM/PNG image."""

from __future__ import annotations

import hashlib
import io
import struct
import warnings
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import InvalidMapError, shown, suggest
from trailerplan.maps.model import (
    DEFAULT_LIMITS,
    MAX_COORDINATE,
    MAX_RESOLUTION,
    MIN_RESOLUTION,
    GridMap,
    MapLimits,
    as_finite,
)
from trailerplan.maps.stations import load_stations_file, stations_file

__all__ = ["load_ros_map", "occupancy_from_image", "ros_map_from_bytes"]

_KEYS = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}

# The image formats of a map_server map. Pillow would open some forty others, each its own
# decoder and its own surprises; a map has no use for them.
_FORMATS = ("PNG", "PPM")  # PPM is Pillow's reader of PGM (and PBM, PPM)


def _num(doc: dict[str, Any], key: str, src: str) -> float:
    if key not in doc:
        raise InvalidMapError("is required", field=key, source=src)
    v = as_finite(doc[key])
    if v is None:
        raise InvalidMapError(
            f"must be a finite number within ±{MAX_COORDINATE:g}",
            field=key,
            source=src,
        )
    return v


def occupancy_from_image(
    pixels: np.ndarray,
    *,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
    alpha: np.ndarray | None = None,
) -> np.ndarray:
    """Blocked cells of a map_server image, rows flipped so row 0 is the lower edge.

    Cells that are neither free nor occupied are unknown, and unknown blocks.
    ``trinary`` and ``scale`` modes agree on that reading: a scale-mode cell
    between the thresholds is only "maybe occupied", which blocks too.

    Args:
        pixels: (H, W) uint8 grey values, row 0 at the top (image order).
        negate: map_server's ``negate``.
        occupied_thresh: Occupancy probability above which a cell is occupied.
        free_thresh: Occupancy probability below which a cell is free.
        alpha: Optional (H, W) alpha; fully transparent cells are unknown.

    Returns:
        (H, W) bool, True = blocked.
    """
    return _classify(pixels, negate, occupied_thresh, free_thresh, alpha)[0]


def _classify(
    pixels: np.ndarray, negate: bool, occupied_thresh: float, free_thresh: float, alpha: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """``(blocked, unknown)`` of a map_server image, both flipped so row 0 is the lower edge."""
    # The thresholds applied to the 256 grey levels once, then looked up per pixel: the same
    # comparisons as on every pixel's occupancy, without a float copy of the image.
    p = np.arange(256, dtype=float) / 255.0
    occupancy = p if negate else 1.0 - p
    free = (occupancy < free_thresh)[pixels]
    unknown = ((occupancy >= free_thresh) & (occupancy <= occupied_thresh))[pixels]
    if alpha is not None:
        free &= alpha > 0
        unknown |= alpha == 0
    return np.ascontiguousarray(~free[::-1]), np.ascontiguousarray(unknown[::-1])


def load_ros_map(
    yaml_path: str | Path, limits: MapLimits = DEFAULT_LIMITS, name: str | None = None
) -> GridMap:
    """Load and validate a map_server YAML and its image.

    Raises:
        InvalidMapError: naming the file and the problem; nothing half-loaded is returned.
    """
    yaml_path = Path(yaml_path)
    folder = yaml_path.parent

    def image(fname: str) -> bytes:
        return (folder / fname).resolve().read_bytes()

    raw = read_bytes(yaml_path, InvalidMapError)
    loaded = ros_map_from_bytes(raw, image, limits, name=name or yaml_path.stem, source=str(yaml_path))
    # A raster has no place for named points: its stations live in a YAML beside it.
    beside = stations_file(yaml_path)
    if beside.exists():
        from dataclasses import replace

        loaded = replace(loaded, stations=load_stations_file(beside))
    return loaded


def ros_map_from_bytes(
    raw: bytes,
    image: Callable[[str], bytes],
    limits: MapLimits = DEFAULT_LIMITS,
    *,
    name: str,
    source: str,
    grey_out: list[tuple[np.ndarray, bool, float, float, str]] | None = None,
) -> GridMap:
    """Validate a map_server YAML's bytes and decode its image, with no file system involved.

    Args:
        raw: The YAML file's bytes.
        image: Returns the bytes of the image the YAML names (raises ``OSError`` if it cannot).
        limits: Size limits (cells are checked from the image header, before decoding).
        name: The map's name.
        source: Named in messages, and the map's ``source``.
        grey_out: If given, gets the image's grey levels, ``negate``, the thresholds and
            the mode appended (a costmap filter mask's values come from them).

    Raises:
        InvalidMapError: naming the field and the problem.
    """
    src = source
    doc = parse_text(raw, "yaml", InvalidMapError, source=src)
    if not isinstance(doc, dict):
        raise InvalidMapError("must be a YAML mapping", source=src)
    unknown = sorted(map(str, set(doc) - _KEYS))
    if unknown:
        raise InvalidMapError(f"unknown key {shown(unknown[0])}{suggest(unknown[0], _KEYS)}", source=src)
    if not isinstance(doc.get("image"), str) or not doc["image"]:
        raise InvalidMapError("is required and must be a file name", field="image", source=src)
    resolution = _num(doc, "resolution", src)
    if not MIN_RESOLUTION <= resolution <= MAX_RESOLUTION:
        raise InvalidMapError(
            f"must lie in [{MIN_RESOLUTION}, {MAX_RESOLUTION}] m, got {resolution:g}",
            field="resolution",
            source=src,
        )
    origin = doc.get("origin")
    if not isinstance(origin, list) or len(origin) != 3 or not all(as_finite(v) is not None for v in origin):
        raise InvalidMapError(
            f"must be [x, y, yaw] of finite numbers within ±{MAX_COORDINATE:g} m", field="origin", source=src
        )
    if origin[2] != 0:
        raise InvalidMapError(f"rotated maps are not supported (yaw {origin[2]})", field="origin", source=src)
    occ = _num(doc, "occupied_thresh", src)
    free = _num(doc, "free_thresh", src)
    if not 0 <= free < occ <= 1:
        raise InvalidMapError(
            f"thresholds out of order: need 0 <= free_thresh ({free}) < occupied_thresh ({occ}) <= 1",
            field="free_thresh",
            source=src,
        )
    mode = doc.get("mode", "trinary")
    if mode not in ("trinary", "scale"):
        raise InvalidMapError(f"must be trinary or scale, got {shown(mode)}", field="mode", source=src)
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise InvalidMapError(f"must be 0 or 1, got {shown(negate)}", field="negate", source=src)

    label = _label(doc["image"])
    try:
        image_bytes = image(doc["image"])
    except OSError as exc:
        raise InvalidMapError(
            f"image {label} cannot be read ({exc.strerror})", field="image", source=src
        ) from None
    blocked, unknown_cells = _decode_image(image_bytes, label, src, limits, bool(negate), occ, free)
    if grey_out is not None:
        grey_out.append((_read_grey(image_bytes, label, src, limits)[0], bool(negate), occ, free, mode))
    digest = hashlib.sha256(raw + b"\0" + image_bytes).hexdigest()
    return GridMap(
        name=name,
        source=src,
        kind="ros",
        resolution=resolution,
        origin=(float(origin[0]), float(origin[1])),
        blocked=blocked,
        blocked_inner=blocked,
        content_hash=digest,
        unknown=unknown_cells,
    )


def _label(name: str) -> str:
    """The image's file name as messages show it: as written if short, else cut and quoted."""
    return name if len(name) <= 40 and name.isprintable() else shown(name)


def _decode_image(
    data: bytes,
    image_name: str,
    src: str,
    limits: MapLimits,
    negate: bool,
    occ: float,
    free: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Decode a map image within the limits: every size is checked before the work it causes.

    Opening reads the header alone; the cells it declares are checked against
    ``limits.max_cells`` before any pixel is decoded (a 42 kB PNG can declare
    6000 x 6000). Our check is the binding one, so Pillow's own, process-wide,
    ``Image.MAX_IMAGE_PIXELS`` is left as the application set it. A PNG whose
    compressed data ends early would decode without complaint, its missing
    rows black, so its data is measured first; a short PGM Pillow refuses
    itself (``ImageFile.LOAD_TRUNCATED_IMAGES`` is off, and we never turn it on).
    """

    def bad(why: str) -> InvalidMapError:
        return InvalidMapError(f"image {image_name} {why}", field="image", source=src)

    grey, alpha = _read_grey(data, image_name, src, limits)
    blocked, unknown = _classify(grey, negate, occ, free, alpha)
    runs = _runs(blocked)
    if runs > limits.max_runs:
        raise bad(
            f"has {runs} separate stretches of blocked cells, over the limit of {limits.max_runs} "
            "(noise or dithering, not a map: each stretch becomes a collision shape)"
        )
    return blocked, unknown


def _read_grey(
    data: bytes, image_name: str, src: str, limits: MapLimits
) -> tuple[np.ndarray, np.ndarray | None]:
    """An image's (H, W) grey levels and alpha (if any), every size checked before decoding."""

    def bad(why: str) -> InvalidMapError:
        return InvalidMapError(f"image {image_name} {why}", field="image", source=src)

    try:
        with warnings.catch_warnings():
            # Our own cell limit, checked on the header below, is the one that applies.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(io.BytesIO(data), formats=_FORMATS)
    except Image.DecompressionBombError:
        raise bad(f"declares more pixels than any map may have (limit {limits.max_cells} cells)") from None
    except Image.UnidentifiedImageError:
        if data.startswith(b"\x89PNG\r\n\x1a\n"):
            raise bad("is a PNG that cannot be read up to its pixel data (malformed or cut short)") from None
        raise bad("is not a PGM or PNG image") from None
    except (OSError, SyntaxError, ValueError, struct.error) as exc:
        raise bad(f"cannot be decoded ({_reason(exc)})") from None
    try:
        with img:
            w, h = img.size
            if w * h > limits.max_cells:
                raise bad(f"has {w} x {h} = {w * h} cells, over the limit of {limits.max_cells}")
            short = _png_shortfall(data) if img.format == "PNG" else None
            if short is not None:
                raise bad(short)
            img.load()
            alpha = np.asarray(img.getchannel("A")) if "A" in img.getbands() else None
            grey = np.asarray(img.convert("L"))
    except InvalidMapError:
        raise
    except (OSError, SyntaxError, ValueError, struct.error, zlib.error) as exc:
        why = "is truncated" if "truncated" in str(exc).lower() else f"cannot be decoded ({_reason(exc)})"
        raise bad(why) from None
    if grey.size == 0:
        raise bad("is empty")
    return grey, alpha


def _reason(exc: BaseException) -> str:
    # Pillow's messages are its own, but may carry header fields: never at length.
    text = str(exc) or type(exc).__name__
    return text if len(text) <= 80 else text[:77] + "..."


def _runs(blocked: np.ndarray) -> int:
    """Stretches of blocked cells, row by row: the most rectangles ``merge_rectangles`` can make."""
    starts = blocked[:, 1:] & ~blocked[:, :-1]
    return int(np.count_nonzero(starts) + np.count_nonzero(blocked[:, 0]))


# Channels of each PNG colour type: grey, -, RGB, palette, grey + alpha, -, RGBA.
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
# The seven passes of Adam7 interlacing: (first column, first row, column step, row step).
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))
# Decompressed bytes looked at per step while a PNG's data is measured (the rest is dropped).
_PIECE = 1 << 20


def _png_shortfall(data: bytes) -> str | None:
    """``None`` if a PNG's compressed data holds every row its header declares, else what it holds.

    Pillow stops without complaint where the compressed stream ends and leaves
    the rows after it black, so a PNG declaring 6000 x 6000 that carries one row
    would load as a map of 36 million cells, nearly all blocked. The data is
    decompressed here in pieces, each kept only long enough to be counted.
    Anything malformed is left for Pillow to report.
    """
    view = memoryview(data)
    expected = row = interlace = 0
    got, pos, seen = 0, 8, False
    inflate = zlib.decompressobj()
    while pos + 8 <= len(view) and not inflate.eof:
        length, kind = struct.unpack(">I4s", view[pos : pos + 8])
        body = view[pos + 8 : pos + 8 + length]
        if kind == b"IHDR" and len(body) == 13:
            w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            bits = depth * _PNG_CHANNELS.get(colour, 4)
            row = 1 + (w * bits + 7) // 8  # a filter byte, then the pixels
            passes = _ADAM7 if interlace else ((0, 0, 1, 1),)
            for x0, y0, dx, dy in passes:
                pw, ph = -(-(w - x0) // dx), -(-(h - y0) // dy)
                if pw > 0 and ph > 0:
                    expected += ph * (1 + (pw * bits + 7) // 8)
        elif kind == b"IDAT":
            if not expected:
                return None
            seen = True
            chunk: bytes | memoryview = body
            while chunk and got < expected:
                got += len(inflate.decompress(chunk, _PIECE))
                chunk = inflate.unconsumed_tail
            if got >= expected:
                return None
        elif seen or kind == b"IEND":
            break  # the image data is one run of IDAT chunks
        pos += 12 + length
    if not expected:
        return None
    if interlace:
        return f"is truncated: its data ends after {got} of the {expected} bytes its header declares"
    return f"is truncated: its data holds {got // row} of the {expected // row} rows its header declares"
