"""map_server images under hostile conditions: sizes checked before the work, short data refused."""

from __future__ import annotations

import io
import struct
import time
import zlib

import numpy as np
import pytest
from PIL import Image, ImageFile

from trailerplan.errors import InvalidMapError
from trailerplan.maps.model import MapLimits
from trailerplan.maps.ros import ros_map_from_bytes

YAML = b"image: m.png\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


def load(image: bytes, limits: MapLimits | None = None, yaml: bytes = YAML):
    return ros_map_from_bytes(yaml, lambda _: image, limits or MapLimits(), name="m", source="m.yaml")


def refusal(image: bytes, limits: MapLimits | None = None, yaml: bytes = YAML) -> InvalidMapError:
    with pytest.raises(InvalidMapError) as info:
        load(image, limits, yaml)
    return info.value


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def grey_png(w: int, h: int, rows: list[bytes], interlace: int = 0) -> bytes:
    """An 8-bit grey PNG of the given filtered rows (filter byte included), one zlib stream."""
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, interlace)
    z = zlib.compressobj(9)
    data = b"".join(z.compress(r) for r in rows) + z.flush()
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", data) + _chunk(b"IEND", b"")


def checkerboard(n: int) -> bytes:
    """A one-pixel checkerboard PNG of n x n: 42 kB at 6000 x 6000, and half its cells start a run."""
    a, b = b"\0" + bytes([0, 254] * (n // 2)), b"\0" + bytes([254, 0] * (n // 2))
    return grey_png(n, n, [a if r % 2 else b for r in range(n)])


def adam7_rows(w: int, h: int, value: int) -> list[bytes]:
    """The rows of the seven Adam7 passes of a w x h grey image of one value."""
    rows = []
    for x0, y0, dx, dy in ADAM7:
        pw, ph = -(-(w - x0) // dx), -(-(h - y0) // dy)
        rows += [b"\0" + bytes([value]) * pw] * (ph if pw > 0 else 0)
    return rows


# (first column, first row, column step, row step) of each pass, from the PNG specification.
ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))
INTERLACED = adam7_rows(30, 20, 254)


# Rows that do not compress: a PNG of them is cut inside its pixel data.
NOISE = np.random.default_rng(1).integers(0, 256, (100, 100), dtype=np.uint8)


def saved(img: Image.Image, **kw) -> bytes:
    buf = io.BytesIO()
    img.save(buf, **kw)
    return buf.getvalue()


@pytest.mark.parametrize(
    "image",
    [
        saved(Image.new("L", (30, 20), 254), format="PNG"),
        saved(Image.new("I;16", (30, 20), 65000), format="PNG"),
        saved(Image.new("1", (30, 20), 1), format="PNG"),
        saved(Image.new("P", (30, 20), 0), format="PNG"),
        saved(Image.new("LA", (30, 20), (254, 255)), format="PNG"),
        saved(Image.new("RGB", (30, 20), (254, 254, 254)), format="PNG"),
        saved(Image.new("RGBA", (31, 21), (254, 254, 254, 255)), format="PNG", compress_level=0),
        grey_png(30, 20, INTERLACED, interlace=1),
        saved(Image.new("L", (30, 20), 254), format="PPM"),  # a PGM
    ],
    ids=["grey", "grey16", "1-bit", "palette", "grey+alpha", "rgb", "rgba", "interlaced", "pgm"],
)
def test_whole_images_of_every_kind_load(image):
    m = load(image)
    assert m.shape in ((20, 30), (21, 31))
    assert m.blocked.dtype == bool


def test_whole_free_images_are_free():
    assert not load(grey_png(30, 20, INTERLACED, interlace=1)).blocked.any()
    assert not load(grey_png(30, 20, [b"\0" + bytes([254] * 30)] * 20)).blocked.any()


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (grey_png(100, 100, [b"\0" + bytes([254] * 100)]), "holds 1 of the 100 rows its header declares"),
        (grey_png(100, 100, []), "holds 0 of the 100 rows"),
        (
            grey_png(30, 20, INTERLACED[:-3], interlace=1),
            f"data ends after {sum(map(len, INTERLACED[:-3]))} of the {sum(map(len, INTERLACED))} bytes",
        ),
        # Cut mid-file: the IDAT chunk is short, so is the stream.
        (grey_png(100, 100, [b"\0" + NOISE[r].tobytes() for r in range(100)])[:-400], "is truncated"),
    ],
    ids=["one row", "no rows", "interlaced, last pass short", "cut file"],
)
def test_a_png_short_of_rows_is_refused(image, message):
    # Pillow alone would load the first, with 99 black rows: a map nearly all blocked.
    err = refusal(image)
    assert err.field == "image" and message in str(err), str(err)
    assert str(err).startswith("m.yaml: image: image m.png is truncated")


def test_a_short_pgm_is_refused_and_pillow_is_left_strict():
    pgm = saved(Image.new("L", (30, 20), 254), format="PPM")
    assert "is truncated" in str(refusal(pgm[:-31]))
    assert ImageFile.LOAD_TRUNCATED_IMAGES is False
    assert Image.MAX_IMAGE_PIXELS == 89_478_485  # Pillow's own, not changed by loading maps


def test_the_checkerboard_bomb_is_refused_from_its_header():
    png = checkerboard(6000)
    assert len(png) < 50_000  # 36 million cells in 42 kB
    t0 = time.process_time()
    err = refusal(png)
    assert time.process_time() - t0 < 0.2  # nothing decoded
    assert err.field == "image"
    assert "has 6000 x 6000 = 36000000 cells, over the limit of 10000000" in str(err)


def test_a_one_row_png_declaring_6000_squared_is_refused_before_anything_is_decoded():
    err = refusal(grey_png(6000, 6000, [b"\0" + bytes([254] * 6000)]))
    assert err.field == "image" and "over the limit" in str(err)
    err = refusal(grey_png(3000, 3000, [b"\0" + bytes([254] * 3000)]))
    assert "holds 1 of the 3000 rows" in str(err)


def test_fragmented_images_are_refused_by_their_runs():
    # 1200 x 1200, a checkerboard: 720,000 stretches of blocked cells, each a collision box.
    t0 = time.process_time()
    err = refusal(checkerboard(1200))
    assert time.process_time() - t0 < 1.0  # counted with numpy, before any box is built
    assert err.field == "image"
    assert "has 720000 separate stretches of blocked cells, over the limit of 500000" in str(err)
    assert load(checkerboard(200), MapLimits(max_runs=20_000)).shape == (200, 200)
    assert "over the limit of 19999" in str(refusal(checkerboard(200), MapLimits(max_runs=19_999)))


@pytest.mark.parametrize("fmt", ["BMP", "GIF", "TIFF"])
def test_formats_other_than_pgm_and_png_are_refused(fmt):
    err = refusal(saved(Image.new("L", (30, 20), 254), format=fmt))
    assert err.field == "image" and str(err).endswith("image m.png is not a PGM or PNG image")


def test_messages_cut_what_the_yaml_says():
    long = "x" * 100_000
    cases = [
        (YAML + f"mode: {long}\n".encode(), "mode: must be trinary or scale, got 'xxx"),
        (
            YAML + f"negate: [{', '.join(['1'] * 1000)}]\n".encode(),
            "negate: must be 0 or 1, got a list of 1000",
        ),
        (YAML + f"{long[:1000]}: 1\n".encode(), "unknown key 'xxx"),  # a plain key has at most 1024
        (YAML.replace(b"m.png", long.encode()), "image: image 'xxx"),
    ]
    png = saved(Image.new("L", (3, 3), 0), format="BMP")  # refused, so the image's name is shown
    for yaml, start in cases:
        err = refusal(png, yaml=yaml)
        assert start in str(err) and len(str(err)) < 200, str(err)[:300]
