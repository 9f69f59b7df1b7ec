"""The map as a picture for the viewer: one palette PNG, one colour per cell class.

Pillow is imported inside the function: only the routes that draw pay for it.
"""

from __future__ import annotations

import io
import math

import numpy as np

from trailerplan.maps.classes import cell_classes
from trailerplan.maps.model import GridMap

__all__ = ["MAP_COLOURS", "MAX_IMAGE_SIDE", "map_png"]

# Indexed by the class codes of trailerplan.maps.classes (free, obstacle, unknown, keepout, outside).
MAP_COLOURS = ((255, 255, 255), (70, 70, 70), (190, 200, 214), (246, 178, 178), (140, 140, 140))
# Big scans are shrunk to this many pixels on their longer side; a blocked
# class always wins a shrunk pixel, so thin walls stay visible.
MAX_IMAGE_SIDE = 4096


def _shrink(classes: np.ndarray, k: int) -> np.ndarray:
    h, w = classes.shape
    hh, ww = math.ceil(h / k), math.ceil(w / k)
    padded = np.zeros((hh * k, ww * k), dtype=classes.dtype)
    padded[:h, :w] = classes
    blocks = padded.reshape(hh, k, ww, k)
    # Priority obstacle > keepout > outside > unknown > free, so walls survive shrinking.
    rank = np.array([0, 4, 1, 3, 2], dtype=np.uint8)
    unrank = np.argsort(rank).astype(np.uint8)
    return unrank[rank[blocks].max(axis=(1, 3))]


def map_png(m: GridMap) -> bytes:
    """The map's cells as a PNG, north up, covering exactly ``m.extent``.

    Examples:
        >>> from trailerplan.maps.bundled import load_map
        >>> map_png(load_map("nav2-depot"))[:4] == bytes([0x89]) + b"PNG"
        True
    """
    from PIL import Image

    classes = cell_classes(m)
    k = max(1, math.ceil(max(classes.shape) / MAX_IMAGE_SIDE))
    if k > 1:
        classes = _shrink(classes, k)
    img = Image.fromarray(np.ascontiguousarray(classes[::-1]))  # "L", made "P" by the palette
    img.putpalette([c for rgb in MAP_COLOURS for c in rgb])
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()
