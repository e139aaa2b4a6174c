"""map_server maps: the Turtlebot3 world's counts, exact trinary round trip, modes, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from slam_ann.errors import LogFormatError
from slam_ann.grid.spec import GridSpec, OccupancyMap
from slam_ann.io import map_server
from slam_ann.io.map_server import read_map, save_map_png, write_map

TB3_COUNTS = (6546, 7934, 13600)  # occupied / free / unknown, ../shared/worlds/README.md


def counts(m: OccupancyMap) -> tuple[int, int, int]:
    o = m.occupancy
    return int((o == 1).sum()), int((o == 0).sum()), int(np.isnan(o).sum())


def small_map(seed: int = 0, h: int = 7, w: int = 11) -> OccupancyMap:
    rng = np.random.default_rng(seed)
    occ = rng.choice(np.array([0.0, 1.0, np.nan], dtype=np.float32), size=(h, w))
    return OccupancyMap(occ, GridSpec(-1.234, 5.678, 0.05, w, h))


def write_yaml(path, image, extra: str = "") -> None:
    path.write_text(
        f"image: {image}\nresolution: 0.1\norigin: [1.0, 2.0, 0.0]\nnegate: 0\n"
        f"occupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}"
    )


def test_turtlebot3_world_counts(data_dir):
    m = read_map(data_dir / "turtlebot3_world.yaml")
    assert counts(m) == TB3_COUNTS
    assert m.grid == GridSpec(-3.8, -3.9, 0.05, 180, 156)


def test_trinary_round_trip_exact(tmp_path, data_dir):
    m = read_map(data_dir / "turtlebot3_world.yaml")
    out = write_map(m, tmp_path / "world.yaml")
    back = read_map(out)
    assert np.array_equal(back.occupancy, m.occupancy, equal_nan=True)
    assert back.grid == m.grid
    # the image is the map_saver image pixel for pixel
    raster = 180 * 156
    assert (tmp_path / "world.pgm").read_bytes()[-raster:] == (
        data_dir / "turtlebot3_world.pgm"
    ).read_bytes()[-raster:]
    text = out.read_text()
    assert "image: world.pgm\n" in text and "origin: [-3.8, -3.9, 0.0]" in text
    sm = small_map()
    back = read_map(write_map(sm, tmp_path / "small.yaml"))
    assert np.array_equal(back.occupancy, sm.occupancy, equal_nan=True) and back.grid == sm.grid


def test_rows_flip_at_the_boundary(tmp_path):
    occ = np.zeros((3, 4), np.float32)
    occ[0, 0] = 1.0  # bottom-left cell (smallest x, smallest y)
    write_map(OccupancyMap(occ, GridSpec(0, 0, 1.0, 4, 3)), tmp_path / "m.yaml")
    pix = np.frombuffer((tmp_path / "m.pgm").read_bytes()[-12:], np.uint8).reshape(3, 4)
    assert pix[2, 0] == 0 and (pix == 254).sum() == 11  # PGM: last row is the bottom


def test_scale_mode_keeps_probabilities(tmp_path):
    p = np.linspace(0, 1, 256, dtype=np.float32).reshape(16, 16)
    p[3, 3] = np.nan
    p[4, 4] = 1 - 205 / 255  # would land exactly on the unknown marker
    m = OccupancyMap(p, GridSpec(0, 0, 0.05, 16, 16))
    back = read_map(write_map(m, tmp_path / "s.yaml", mode="scale"))
    assert np.isnan(back.occupancy[3, 3]) and np.isnan(back.occupancy).sum() == 1
    known = ~np.isnan(p)
    err = np.abs(back.occupancy - p)[known]
    # half a level of rounding; a full level where a cell was nudged off the unknown marker
    nudged = (np.rint((1 - p) * 255) == 205)[known]
    assert nudged.sum() == 2
    assert err[~nudged].max() <= 0.5 / 255 + 1e-7 and err[nudged].max() <= 1 / 255 + 1e-7


def test_raw_mode_round_trip(tmp_path):
    m = small_map(seed=2)
    occ = m.occupancy.copy()
    occ[~np.isnan(occ)] = np.random.default_rng(0).uniform(0, 1, (~np.isnan(occ)).sum())
    m = OccupancyMap(occ, m.grid)
    back = read_map(write_map(m, tmp_path / "r.yaml", mode="raw"))
    assert np.array_equal(np.isnan(back.occupancy), np.isnan(occ))
    assert np.nanmax(np.abs(back.occupancy - occ)) <= 0.005 + 1e-7


def test_negate_p2_and_16_bit(tmp_path):
    # 2 x 3 image, top row first: 0 = black, 255 = white, 205 = grey
    (tmp_path / "a.pgm").write_text("P2\n# ascii\n3 2\n255\n0 255 205\n255 255 0\n")
    write_yaml(tmp_path / "a.yaml", "a.pgm")
    m = read_map(tmp_path / "a.yaml")
    expect = np.array([[0, 0, 1], [1, 0, np.nan]], np.float32)  # bottom row first
    assert np.array_equal(m.occupancy, expect, equal_nan=True)
    assert m.grid == GridSpec(1.0, 2.0, 0.1, 3, 2)
    write_yaml(tmp_path / "n.yaml", "a.pgm", "")
    (tmp_path / "n.yaml").write_text(
        (tmp_path / "n.yaml").read_text().replace("negate: 0", "negate: 1")
    )
    neg = read_map(tmp_path / "n.yaml")
    # negate: v -> 255 - v, so grey 205 reads as 50, i.e. p = 0.80: occupied
    assert np.array_equal(neg.occupancy, np.array([[1, 1, 0], [0, 1, 1]], np.float32))
    img16 = np.array([[0, 65535, 52428]], dtype=">u2")
    (tmp_path / "w.pgm").write_bytes(b"P5 3 1 65535\n" + img16.tobytes())
    write_yaml(tmp_path / "w.yaml", str(tmp_path / "w.pgm"))  # absolute image path
    m16 = read_map(tmp_path / "w.yaml")
    assert np.array_equal(m16.occupancy, np.array([[1, 0, np.nan]], np.float32), equal_nan=True)


def test_yaml_pointing_to_missing_pgm(tmp_path):
    write_yaml(tmp_path / "m.yaml", "gone.pgm")
    with pytest.raises(LogFormatError) as err:
        read_map(tmp_path / "m.yaml")
    msg = str(err.value)
    assert str(tmp_path / "m.yaml") in msg and "'gone.pgm' not found" in msg
    assert "\n" not in msg


def test_bad_yaml_and_pgm(tmp_path):
    (tmp_path / "a.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(10))
    write_yaml(tmp_path / "t.yaml", "a.pgm")
    with pytest.raises(LogFormatError, match="raster is truncated: 10 of 16 bytes"):
        read_map(tmp_path / "t.yaml")
    (tmp_path / "ok.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    write_yaml(tmp_path / "y.yaml", "ok.pgm")
    (tmp_path / "y.yaml").write_text(
        (tmp_path / "y.yaml").read_text().replace("[1.0, 2.0, 0.0]", "[1.0, 2.0, 0.5]")
    )
    with pytest.raises(LogFormatError, match="origin yaw 0.5 is unsupported"):
        read_map(tmp_path / "y.yaml")
    (tmp_path / "k.yaml").write_text("image: ok.pgm\norigin: [0, 0, 0]\n")
    with pytest.raises(LogFormatError, match="lacks the key 'resolution'"):
        read_map(tmp_path / "k.yaml")
    (tmp_path / "p.yaml").write_text("image: ok.pgm\nresolution: [0.05\n")
    with pytest.raises(LogFormatError, match="not valid YAML"):
        read_map(tmp_path / "p.yaml")
    with pytest.raises(LogFormatError, match="not found"):
        read_map(tmp_path / "none.yaml")


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    m = small_map()

    def boom(self, *a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(map_server.Path, "write_text", boom)
    with pytest.raises(OSError):
        write_map(m, tmp_path / "m.yaml")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_png_preview(tmp_path, data_dir):
    m = read_map(data_dir / "turtlebot3_world.yaml")
    out = save_map_png(m, tmp_path / "m.png", trajectory=np.array([[-2, -0.5, 0], [0, 0, 0]]))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["m.png"]


@pytest.mark.parametrize("maxval", [1, 15, 255, 1000, 65535])
@pytest.mark.parametrize("magic", ["P5", "P2"])
def test_pgm_pixels_read_as_stored_for_any_maxval(tmp_path, magic, maxval):
    # Pillow rescales other maxvals to 8 or 16 bit; the reader must give back the stored values.
    v = np.array([[0, maxval // 3, maxval // 2, maxval]])
    if magic == "P5":
        raster = v.astype(np.uint8 if maxval < 256 else ">u2").tobytes()
        data = f"P5\n# comment\n4 1\n{maxval}\n".encode() + raster
    else:
        data = f"P2\n4 1 # comment\n{maxval}\n{' '.join(map(str, v[0]))}\n".encode()
    (tmp_path / "m.pgm").write_bytes(data)
    write_yaml(tmp_path / "m.yaml", "m.pgm", "mode: raw\n")
    raw = read_map(tmp_path / "m.yaml").occupancy[0]  # raw: percent, > 100 unknown
    expect = np.where(v[0] <= 100, v[0] / 100.0, np.nan).astype(np.float32)
    np.testing.assert_array_equal(raw, expect)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"P5 junk", "PGM header is truncated or malformed"),
        (b"P5\n4", "PGM header is truncated or malformed"),
        (b"P5 0 1 255\n", "PGM header is truncated or malformed"),
        (b"P5 1 1 0\n\x00", "PGM header is truncated or malformed"),
        (b"P6\n1 1\n255\n\x00\x00\x00", r"not a PGM image \(magic b'P6'"),
        (b"P5 2 1 1000\n\x00\x00\x00", "raster is truncated: 3 of 4 bytes"),
        (b"P2\n3 2\n255\n0 255 205\n255\n", "ASCII PGM holds fewer than 6 pixel values"),
        (b"P2\n3 2\n255\n0 255 x05\n255 1 1\n", "must be integers in 0..255"),
        (b"P2\n3 2\n255\n0 256 205\n255 1 1\n", "must be integers in 0..255"),
        (b"P2 60000 60000 255\n1 2 3\n", "fewer than 3600000000 pixel values"),
    ],
)
def test_bad_pgm_is_one_line_naming_the_file(tmp_path, data, match):
    (tmp_path / "bad.pgm").write_bytes(data)
    write_yaml(tmp_path / "b.yaml", "bad.pgm")
    with pytest.raises(LogFormatError, match=match) as err:
        read_map(tmp_path / "b.yaml")
    assert str(err.value).startswith(str(tmp_path / "bad.pgm")) and "\n" not in str(err.value)


def test_pgm_header_comments_longer_than_one_read(tmp_path):
    # The header is read in chunks: a token or comment across a chunk's end still parses.
    comment = b"# " + b"x" * (2 * map_server.HEADER_CHUNK) + b"\n"
    (tmp_path / "m.pgm").write_bytes(b"P5\n" + comment + b"3 1\n" + comment + b"255\n\x00\xfe\xcd")
    write_yaml(tmp_path / "m.yaml", "m.pgm")
    occ = read_map(tmp_path / "m.yaml").occupancy
    np.testing.assert_array_equal(occ, np.array([[1, 0, np.nan]], np.float32))


def test_yaml_that_is_not_utf8_names_the_file_and_byte_offset(tmp_path):
    (tmp_path / "ok.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    (tmp_path / "u.yaml").write_bytes(b"image: ok.pgm\nresolution: 0.05 # \xff\n")
    with pytest.raises(LogFormatError) as err:
        read_map(tmp_path / "u.yaml")
    msg = str(err.value)
    assert msg.startswith(str(tmp_path / "u.yaml")) and "\n" not in msg
    assert "not valid UTF-8: byte 0xff at offset 33" in msg


@pytest.mark.parametrize(
    "origin",
    [
        "[1.0, 2.0]",
        "[1.0, 2.0, 0.0, 0.0]",
        "[1.0, .nan, 0.0]",
        "[1.0, .inf, 0.0]",
        "[x, 2, 0]",
        "[true, 2, 0]",
        "1.0",
        "null",
    ],
)
def test_origin_must_be_three_finite_numbers(tmp_path, origin):
    (tmp_path / "ok.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    write_yaml(tmp_path / "o.yaml", "ok.pgm")
    text = (tmp_path / "o.yaml").read_text().replace("[1.0, 2.0, 0.0]", origin)
    (tmp_path / "o.yaml").write_text(text)
    with pytest.raises(LogFormatError) as err:
        read_map(tmp_path / "o.yaml")
    msg = str(err.value)
    assert msg.startswith(str(tmp_path / "o.yaml")) and "\n" not in msg
    assert "origin must be [x, y, yaw], 3 finite numbers, found" in msg


def test_resolution_that_puts_the_map_at_infinity_is_refused(tmp_path, data_dir):
    # resolution 1e308 is finite and > 0, but 180 cells of it are not: the extent was inf
    (tmp_path / "w.pgm").write_bytes((data_dir / "turtlebot3_world.pgm").read_bytes())
    text = (data_dir / "turtlebot3_world.yaml").read_text().replace("turtlebot3_world.pgm", "w.pgm")
    (tmp_path / "w.yaml").write_text(text.replace("resolution: 0.050000", "resolution: 1e308"))
    with pytest.raises(LogFormatError, match=r"resolution 1e\+308 m and origin .* infinity") as e:
        read_map(tmp_path / "w.yaml")
    assert str(e.value).startswith(str(tmp_path / "w.yaml"))
