"""map_server maps: a PGM image plus a YAML sidecar, read and written as ROS's map_server does.

YAML keys: ``image`` (relative to the YAML's folder, or absolute), ``resolution`` (m/cell),
``origin [x, y, yaw]`` (the lower-left corner of the lower-left pixel; yaw must be 0),
``negate``, ``occupied_thresh``, ``free_thresh`` and ``mode`` (``trinary`` default, ``scale``,
``raw``). A pixel ``v`` (``negate`` turns it into ``maxval - v``) has occupancy
``p = (maxval - v) / maxval``:

* ``trinary``: occupied (1) where ``p > occupied_thresh``, free (0) where ``p < free_thresh``,
  unknown (NaN) otherwise; written as 0 / 254 / 205 as map_saver does, so a trinary map round
  trips exactly;
* ``scale``: ``p`` itself, to 1/255; the pixel 205 marks unknown (a known cell that would land on
  205 is written as 204 or 206, whichever is nearer);
* ``raw``: the pixel is the occupancy in percent (0..100), anything above is unknown.

PGM row 0 is the top of the map (largest y); ``OccupancyMap`` row 0 is the bottom, so rows are
flipped at this boundary. Read: binary P5 (8 or 16 bit) and ASCII P2 PGMs, parsed here (pixel
values as stored, any maxval), and other images (PNG, ...) through Pillow. Written: binary P5,
8 bit.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from slam_ann.errors import DataError, LogFormatError, MissingDependencyError
from slam_ann.grid.spec import FREE_THRESH, OCCUPIED_THRESH, GridSpec, OccupancyMap
from slam_ann.io.atomic import atomic_path

MODES = ("trinary", "scale", "raw")
# map_saver's pixel values (8 bit)
PIXEL_OCCUPIED = 0
PIXEL_FREE = 254
PIXEL_UNKNOWN = 205
MAXVAL_8 = 255
MAXVAL_16 = 65535
RAW_UNKNOWN = 255  # raw mode: occupancy percent 0..100, -1 (255 as uint8) unknown
PERCENT = 100.0
PGM_MAGICS = (b"P5", b"P2")


def _read_magic(path: Path) -> bytes:
    with open(path, "rb") as f:
        return f.read(2)


#: Bytes read at a time while looking for the end of a PGM header (comments may make it long).
HEADER_CHUNK = 4096
#: One header token, after any whitespace and ``#`` comments (which run to the end of the line).
PGM_TOKEN = re.compile(rb"(?:\s|#[^\r\n]*)*([^\s#]+)")


def _pgm_header(path: Path, magic: bytes) -> tuple[int, int, int, int]:
    """``(width, height, maxval, raster offset)`` of a PGM: 4 header tokens (magic, width,
    height, maxval) and exactly one whitespace byte before the raster (netpbm's pgm(5))."""
    with open(path, "rb") as f:
        data = f.read(HEADER_CHUNK)
        while True:
            tokens, pos = [], 0
            while len(tokens) < 4 and (m := PGM_TOKEN.match(data, pos)) is not None:
                tokens.append(m[1])
                pos = m.end()
            if len(tokens) == 4 and pos < len(data):
                break  # a token that ends where the data ends may go on in the next chunk
            more = f.read(HEADER_CHUNK)
            if not more:
                break
            data += more
    numbers = tokens[1:]
    if (
        len(tokens) < 4
        or pos >= len(data)
        or not data[pos : pos + 1].isspace()
        or tokens[0] != magic
        or not all(t.isdigit() for t in numbers)
        or int(numbers[0]) < 1
        or int(numbers[1]) < 1
        or not 0 < int(numbers[2]) < 65536
    ):
        raise LogFormatError(
            f"{path}: PGM header is truncated or malformed; expected width, height >= 1 and "
            "0 < maxval < 65536"
        )
    width, height, maxval = (int(t) for t in numbers)
    return width, height, maxval, pos + 1


def _read_pgm(path: Path) -> tuple[np.ndarray, int]:
    """``(pixels (H, W) int64 as stored in the file, maxval)`` of a P5 (8 or 16 bit, big endian)
    or P2 PGM; every failure is a one-line ``LogFormatError`` naming the file. The raster size is
    checked against the file's before anything is allocated, so a building-sized map needs no
    image library's size guard and a lying header no memory."""
    magic = _read_magic(path)
    if magic not in PGM_MAGICS:
        raise LogFormatError(f"{path}: not a PGM image (magic {magic!r}, expected P5 or P2)")
    width, height, maxval, offset = _pgm_header(path, magic)
    _check_raster_size(path, magic, width, height, maxval, path.stat().st_size - offset)
    n = width * height
    if magic == b"P5":
        dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
        img = np.fromfile(path, dtype=dtype, count=n, offset=offset).astype(np.int64)
    else:
        img = _read_p2_values(path, offset, width, height, maxval)
    return img.reshape(height, width), maxval


def _read_p2_values(path: Path, offset: int, width: int, height: int, maxval: int) -> np.ndarray:
    # ASCII raster: decimal values separated by whitespace (comments allowed, as in the header).
    with open(path, "rb") as f:
        f.seek(offset)
        text = f.read()
    words = b" ".join(line.split(b"#", 1)[0] for line in text.splitlines()).split()
    n = width * height
    if len(words) < n:
        raise LogFormatError(
            f"{path}: ASCII PGM holds fewer than {n} pixel values ({width}x{height})"
        )
    words = words[:n]
    if not all(w.isdigit() for w in words) or any(int(w) > maxval for w in words):
        raise LogFormatError(
            f"{path}: PGM pixel values are malformed ({width}x{height}, maxval {maxval}); "
            f"they must be integers in 0..{maxval}"
        )
    return np.array([int(w) for w in words], dtype=np.int64)


def _check_raster_size(
    path: Path, magic: bytes, width: int, height: int, maxval: int, have: int
) -> None:
    n = width * height
    if magic == b"P5":
        need = n * (1 if maxval < 256 else 2)
        if have < need:
            raise LogFormatError(
                f"{path}: PGM raster is truncated: {max(have, 0)} of {need} bytes "
                f"({width}x{height}, maxval {maxval})"
            )
    elif have < 2 * n - 1:  # P2: at least one digit per pixel and a separator between pixels
        raise LogFormatError(
            f"{path}: ASCII PGM holds fewer than {n} pixel values ({width}x{height})"
        )


def _read_other_image(path: Path) -> tuple[np.ndarray, int, np.ndarray | None]:
    try:
        from PIL import Image
    except ImportError:
        raise MissingDependencyError(
            "map images other than PGM need Pillow: pip install pillow"
        ) from None
    try:
        with Image.open(path) as im:
            im.load()
            alpha = None
            if im.mode in ("LA", "RGBA", "PA") or "transparency" in im.info:
                rgba = np.asarray(im.convert("RGBA"), dtype=np.int64)
                alpha = rgba[..., 3] < MAXVAL_8
                gray = rgba[..., :3].mean(axis=-1)
            elif im.mode in ("I;16", "I;16B", "I"):
                gray = np.asarray(im, dtype=np.int64)
                return gray, MAXVAL_16, None
            else:
                gray = np.asarray(im.convert("RGB"), dtype=np.int64).mean(axis=-1)
    except OSError as err:
        raise LogFormatError(f"{path}: cannot read map image ({err})") from None
    # map_server averages the colour channels
    return np.rint(gray).astype(np.int64), MAXVAL_8, alpha


def _yaml_float(yaml_path: Path, doc: dict, key: str, default: float | None = None) -> float:
    if key not in doc:
        if default is None:
            raise LogFormatError(f"{yaml_path}: map YAML lacks the key {key!r}")
        return default
    try:
        v = float(doc[key])
    except (TypeError, ValueError):
        raise LogFormatError(f"{yaml_path}: {key} must be a number, found {doc[key]!r}") from None
    if not math.isfinite(v):
        raise LogFormatError(f"{yaml_path}: {key} must be finite, found {v}")
    return v


def _yaml_origin(yaml_path: Path, origin: Any) -> list[float]:
    # map_server reads exactly [x, y, yaw]; a short list is a hand-written mistake, not yaw 0.
    expect = "origin must be [x, y, yaw], 3 finite numbers"
    if not isinstance(origin, list | tuple) or len(origin) != 3:
        raise LogFormatError(f"{yaml_path}: {expect}, found {origin!r}")
    try:
        if any(isinstance(v, bool) for v in origin):
            raise TypeError  # float(True) is 1.0: a YAML `yes` is no coordinate
        values = [float(v) for v in origin]
    except (TypeError, ValueError):
        raise LogFormatError(f"{yaml_path}: {expect}, found {origin!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise LogFormatError(f"{yaml_path}: {expect}, found {origin!r}")
    return values


def read_map_yaml(yaml_path: str | os.PathLike) -> dict[str, Any]:
    """The parsed and checked YAML of a map, with ``image`` resolved to an absolute path.

    Raises ``LogFormatError`` naming the file (and the field and value, or the byte offset of
    bytes that are not UTF-8) for anything map_server would not read the same way.
    """
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise LogFormatError(f"{yaml_path}: map YAML not found")
    try:
        text = yaml_path.read_bytes().decode("utf-8")
    except OSError as err:
        raise LogFormatError(f"{yaml_path}: cannot read map YAML ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        # YAML files are UTF-8 (map_server writes ASCII); the offset lets a hex editor find it.
        raise LogFormatError(
            f"{yaml_path}: map YAML is not valid UTF-8: byte {err.object[err.start]:#04x} at "
            f"offset {err.start} ({err.reason})"
        ) from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise LogFormatError(f"{yaml_path}: not valid YAML ({err})".replace("\n", " ")) from None
    if not isinstance(doc, dict):
        raise LogFormatError(
            f"{yaml_path}: a map YAML must be a mapping, found {type(doc).__name__}"
        )
    if "image" not in doc or not isinstance(doc["image"], str):
        raise LogFormatError(f"{yaml_path}: map YAML needs an 'image' file name")
    image = Path(doc["image"])
    if not image.is_absolute():
        image = yaml_path.parent / image
    if not image.is_file():
        raise LogFormatError(f"{yaml_path}: image {doc['image']!r} not found (looked for {image})")
    res = _yaml_float(yaml_path, doc, "resolution")
    if not res > 0:
        raise LogFormatError(f"{yaml_path}: resolution must be > 0, found {res}")
    origin = _yaml_origin(yaml_path, doc.get("origin"))
    if origin[2] != 0.0:
        raise LogFormatError(
            f"{yaml_path}: origin yaw {origin[2]} is unsupported; only axis-aligned maps "
            "(yaw 0) are read"
        )
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise LogFormatError(f"{yaml_path}: negate must be 0 or 1, found {negate!r}")
    occ = _yaml_float(yaml_path, doc, "occupied_thresh", OCCUPIED_THRESH)
    free = _yaml_float(yaml_path, doc, "free_thresh", FREE_THRESH)
    if not 0 <= free <= occ <= 1:
        raise LogFormatError(
            f"{yaml_path}: need 0 <= free_thresh <= occupied_thresh <= 1, found "
            f"free_thresh {free}, occupied_thresh {occ}"
        )
    mode = str(doc.get("mode", "trinary"))
    if mode not in MODES:
        raise LogFormatError(f"{yaml_path}: mode must be one of {list(MODES)}, found {mode!r}")
    return {
        "image": image,
        "resolution": res,
        "origin": origin,
        "negate": int(negate),
        "occupied_thresh": occ,
        "free_thresh": free,
        "mode": mode,
    }


def read_map(yaml_path: str | os.PathLike) -> OccupancyMap:
    """Load a map_server map: ``occupancy (H, W)`` float32 (1 occupied, 0 free, NaN unknown for
    trinary maps; probabilities for ``scale``), row 0 the bottom row (smallest y).

    Raises ``LogFormatError`` naming the YAML (and the image) for a missing or malformed file.
    """
    info = read_map_yaml(yaml_path)
    image: Path = info["image"]
    alpha = None
    if image.suffix.lower() == ".pgm" or _read_magic(image) in PGM_MAGICS:
        img, maxval = _read_pgm(image)
    else:
        img, maxval, alpha = _read_other_image(image)
    raw_pixels = img
    v = (maxval - img) if info["negate"] else img
    p = (maxval - v).astype(np.float64) / maxval
    mode = info["mode"]
    if mode == "trinary":
        occ = np.full(img.shape, np.nan, dtype=np.float32)
        occ[p > info["occupied_thresh"]] = 1.0
        occ[p < info["free_thresh"]] = 0.0
    elif mode == "scale":
        occ = p.astype(np.float32)
        unknown_pixel = round(PIXEL_UNKNOWN * maxval / MAXVAL_8)
        occ[raw_pixels == unknown_pixel] = np.nan
    else:
        occ = np.where(v <= PERCENT, v / PERCENT, np.nan).astype(np.float32)
    if alpha is not None:
        occ[alpha] = np.nan
    occ = occ[::-1].copy()  # PGM row 0 is the top
    h, w = occ.shape
    grid = GridSpec(info["origin"][0], info["origin"][1], info["resolution"], w, h)
    if not all(math.isfinite(v) for v in grid.extent):
        raise LogFormatError(
            f"{yaml_path}: resolution {info['resolution']} m and origin {info['origin']} put the "
            f"far corner of the {w}x{h}-cell map at infinity ({grid.extent})"
        )
    return OccupancyMap(occ, grid)


def map_pixels(
    occ_map: OccupancyMap,
    mode: str = "trinary",
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> np.ndarray:
    """``(H, W)`` uint8 pixels of ``occ_map`` in PGM row order (row 0 = top), as ``write_map``
    stores them."""
    if mode not in MODES:
        raise DataError(f"map mode must be one of {list(MODES)}, got {mode!r}")
    occ = occ_map.occupancy
    # A block of rows at a time: float64 temporaries of a whole building-sized map cost more
    # than the SLAM run that made it.
    rows = max(1, MAP_PIXEL_BLOCK_CELLS // max(1, occ.shape[1]))
    out = np.empty(occ.shape, dtype=np.uint8)
    for r0 in range(0, occ.shape[0], rows):
        out[r0 : r0 + rows] = _pixels(occ[r0 : r0 + rows], mode, occupied_thresh, free_thresh)
    return out[::-1]


# Cells converted per block by map_pixels (4 Mi cells: 32 MiB of float64 temporaries at most).
MAP_PIXEL_BLOCK_CELLS = 1 << 22


def _pixels(occ: np.ndarray, mode: str, occupied_thresh: float, free_thresh: float):
    """``map_pixels`` for a block of rows, in the map's row order (row 0 = bottom)."""
    p = occ.astype(np.float64)
    known = ~np.isnan(p)
    if mode == "trinary":
        pix = np.full(p.shape, PIXEL_UNKNOWN, dtype=np.uint8)
        with np.errstate(invalid="ignore"):
            pix[p > occupied_thresh] = PIXEL_OCCUPIED
            pix[p < free_thresh] = PIXEL_FREE
    elif mode == "scale":
        level = np.where(known, (1.0 - np.clip(np.nan_to_num(p), 0, 1)) * MAXVAL_8, PIXEL_UNKNOWN)
        pix = np.rint(level).astype(np.int64)
        # a known cell must not land on the unknown marker: nudge it to the nearer neighbour
        clash = known & (pix == PIXEL_UNKNOWN)
        pix[clash] = np.where(level[clash] < PIXEL_UNKNOWN, PIXEL_UNKNOWN - 1, PIXEL_UNKNOWN + 1)
        pix = pix.astype(np.uint8)
    else:
        pct = np.rint(np.clip(np.nan_to_num(p), 0, 1) * PERCENT)
        pix = np.where(known, pct, RAW_UNKNOWN).astype(np.uint8)
    return pix


def write_map(
    occ_map: OccupancyMap,
    yaml_path: str | os.PathLike,
    mode: str = "trinary",
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> Path:
    """Write ``occ_map`` as ``<stem>.pgm`` (binary P5) next to ``yaml_path`` plus the YAML
    (``image:`` relative), both atomically: on error neither file is left. Returns the YAML path.
    """
    yaml_path = Path(yaml_path)
    if not 0 <= free_thresh <= occupied_thresh <= 1:
        raise DataError(
            f"need 0 <= free_thresh <= occupied_thresh <= 1, got {free_thresh}, {occupied_thresh}"
        )
    pix = map_pixels(occ_map, mode, occupied_thresh, free_thresh)
    h, w = pix.shape
    pgm_path = yaml_path.with_suffix(".pgm")
    g = occ_map.grid
    text = (
        f"image: {pgm_path.name}\n"
        f"mode: {mode}\n"
        f"resolution: {float(g.resolution)!r}\n"
        f"origin: [{float(g.origin_x)!r}, {float(g.origin_y)!r}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {float(occupied_thresh)!r}\n"
        f"free_thresh: {float(free_thresh)!r}\n"
    )
    header = f"P5\n# slam_ann map, mode {mode}\n{w} {h}\n{MAXVAL_8}\n".encode("ascii")
    with atomic_path(yaml_path) as tmp_yaml, atomic_path(pgm_path) as tmp_pgm:
        tmp_pgm.write_bytes(header + np.ascontiguousarray(pix).tobytes())
        tmp_yaml.write_text(text)
        # Both written: commit. The PGM is renamed first (so a YAML never names a missing
        # image), and an old YAML goes before it, so that an interruption between the renames
        # leaves a PGM without a YAML (a reader says "not found"), never the new image under
        # the old YAML's resolution and origin (a mismatched pair).
        yaml_path.unlink(missing_ok=True)
    return yaml_path


def preview_pixels(occ: np.ndarray, max_pixels: int) -> tuple[np.ndarray, int]:
    """``occ (H, W)`` occupancy (NaN unknown) -> a uint8 grey image (white free, black occupied,
    map_server grey unknown) shrunk by the smallest integer ``factor`` that fits ``max_pixels`` on
    its longest side; each output pixel is the darkest of its block, so thin walls survive.
    Returns ``(image (ceil(H/f), ceil(W/f)), factor)``."""
    h, w = occ.shape
    factor = max(1, math.ceil(max(h, w) / max(1, max_pixels)))
    known = ~np.isnan(occ)
    gray = np.full(occ.shape, PIXEL_UNKNOWN, dtype=np.uint8)
    gray[known] = np.rint((1.0 - np.clip(occ[known], 0.0, 1.0)) * MAXVAL_8).astype(np.uint8)
    if factor > 1:
        hh, ww = -(-h // factor) * factor, -(-w // factor) * factor
        padded = np.full((hh, ww), MAXVAL_8, dtype=np.uint8)
        padded[:h, :w] = gray
        gray = padded.reshape(hh // factor, factor, ww // factor, factor).min(axis=(1, 3))
    return gray, factor


# A preview larger than this (pixels on its longest side) is shrunk by an integer factor.
PREVIEW_MAX_PIXELS = 2048
PREVIEW_TRAJECTORY_RGB = (214, 39, 40)
PREVIEW_MARGIN_PX = 18  # strip under the map for the scale bar and caption
SCALE_BAR_STEPS_M = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0)


def save_map_png(
    occ_map: OccupancyMap,
    path: str | os.PathLike,
    trajectory: Any = None,
    title: str | None = None,
) -> Path:
    """A PNG preview of ``occ_map`` (white free, black occupied, grey unknown), one pixel per
    cell (maps wider than ``PREVIEW_MAX_PIXELS`` shrunk, darkest cell wins), north up, with an
    optional ``trajectory`` (a ``Trajectory`` or ``(T, 3)`` / ``(T, 2)`` poses) drawn on top and a
    strip below holding a metric scale bar, the origin and the ``title``. Written atomically;
    returns ``path``.

    Drawn with Pillow, not matplotlib: about 4 bytes per pixel where a matplotlib figure held
    ~110, more than a SLAM run itself (docs/benchmarks.md, "Memory").
    """
    from PIL import Image, ImageDraw

    path = Path(path)
    img, factor = preview_pixels(occ_map.occupancy, PREVIEW_MAX_PIXELS)
    h, w = img.shape
    g = occ_map.grid
    px_m = g.resolution * factor  # metres per pixel
    canvas = Image.new("RGB", (max(w, 160), h + PREVIEW_MARGIN_PX), (255, 255, 255))
    canvas.paste(Image.fromarray(np.ascontiguousarray(img[::-1]), mode="L").convert("RGB"))
    draw = ImageDraw.Draw(canvas)
    if trajectory is not None:
        poses = np.asarray(getattr(trajectory, "poses", trajectory), dtype=np.float64)
        u = (poses[:, 0] - g.origin_x) / px_m
        v = h - (poses[:, 1] - g.origin_y) / px_m
        if len(poses) > 1:
            draw.line(list(zip(u.tolist(), v.tolist(), strict=True)), fill=PREVIEW_TRAJECTORY_RGB)
    # Scale bar: the largest step no longer than a fifth of the image.
    fits = [s for s in SCALE_BAR_STEPS_M if s / px_m <= max(w, 160) / 5] or [SCALE_BAR_STEPS_M[0]]
    bar_m = fits[-1]
    y0 = h + PREVIEW_MARGIN_PX // 2
    x1 = 4 + bar_m / px_m
    draw.line([(4, y0), (x1, y0)], fill=(0, 0, 0), width=3)
    caption = f"{bar_m:g} m   origin ({g.origin_x:.2f}, {g.origin_y:.2f}) m"
    if title:
        caption += f"   {title}"
    draw.text((x1 + 6, y0 - 6), caption, fill=(0, 0, 0))
    with atomic_path(path) as tmp:
        canvas.save(tmp, format="PNG")
    return path
