"""ROS map_server maps: a YAML file and its PGM/PNG image."""

from __future__ import annotations

import hashlib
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

__all__ = ["load_ros_map", "occupancy_from_image", "ros_map_from_bytes", "unknown_from_image"]

_KEYS = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}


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


def unknown_from_image(
    pixels: np.ndarray,
    *,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
    alpha: np.ndarray | None = None,
) -> np.ndarray:
    """Unknown cells of a map_server image: neither free nor occupied, or transparent.

    They block like occupied cells (:func:`occupancy_from_image`); this layer
    only lets pictures tell them apart.

    Returns:
        (H, W) bool, True = unknown, rows flipped so row 0 is the lower edge.
    """
    return _classify(pixels, negate, occupied_thresh, free_thresh, alpha)[1]


def _classify(
    pixels: np.ndarray, negate: bool, occupied_thresh: float, free_thresh: float, alpha: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """``(blocked, unknown)`` of a map_server image, both flipped so row 0 is the lower edge."""
    p = pixels.astype(float) / 255.0
    occupancy = p if negate else 1.0 - p
    free = occupancy < free_thresh
    unknown = (occupancy >= free_thresh) & (occupancy <= occupied_thresh)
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
    return ros_map_from_bytes(raw, image, limits, name=name or yaml_path.stem, source=str(yaml_path))


def ros_map_from_bytes(
    raw: bytes,
    image: Callable[[str], bytes],
    limits: MapLimits = DEFAULT_LIMITS,
    *,
    name: str,
    source: str,
) -> GridMap:
    """Validate a map_server YAML's bytes and decode its image, with no file system involved.

    Args:
        raw: The YAML file's bytes.
        image: Returns the bytes of the image the YAML names (raises ``OSError`` if it cannot).
        limits: Size limits (cells are checked from the image header, before decoding).
        name: The map's name.
        source: Named in messages, and the map's ``source``.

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
    import io
    import warnings

    try:
        with warnings.catch_warnings():
            # Our own cell limit, checked on the header below, is the one that applies.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError:
        raise InvalidMapError(
            f"image {image_name} declares more pixels than any map may have (limit {limits.max_cells} cells)",
            field="image",
            source=src,
        ) from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise InvalidMapError(
            f"image {image_name} cannot be decoded ({exc})", field="image", source=src
        ) from None
    try:
        with img:
            w, h = img.size
            if w * h > limits.max_cells:
                raise InvalidMapError(
                    f"image {image_name} has {w * h} cells, over the limit of {limits.max_cells}",
                    field="image",
                    source=src,
                )
            img.load()
            alpha = np.asarray(img.getchannel("A")) if "A" in img.getbands() else None
            grey = np.asarray(img.convert("L"))
    except InvalidMapError:
        raise
    except (OSError, SyntaxError, ValueError) as exc:
        why = "is truncated" if "truncated" in str(exc).lower() else f"cannot be decoded ({exc})"
        raise InvalidMapError(f"image {image_name} {why}", field="image", source=src) from None
    if grey.size == 0:
        raise InvalidMapError(f"image {image_name} is empty", field="image", source=src)
    return _classify(grey, negate, occ, free, alpha)
