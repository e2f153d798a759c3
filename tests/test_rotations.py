"""f.rotations: the ROTATION (6-DOF) section (C3D-FORMAT.md 5.9, 8.7), issue 13.

Files are generated with the writer (no corpus file has the section); the byte layout is
checked independently with struct, malformed sections by patching the bytes.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

import c3dlazy

F, R, RATIO = 12, 3, 2


def _read(path: str) -> bytes:
    with open(path, "rb") as fh:
        return fh.read()


def _matrices(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(F * RATIO, R, 4, 4))
    m[..., 3, :] = (0, 0, 0, 1)
    m[5, 1] = np.nan                      # one invalid rotation
    return m


def _write(tmp_path, processor: str = "intel", seed: int = 0) -> tuple[str, np.ndarray]:
    m = _matrices(seed)
    pts = np.random.default_rng(seed).normal(size=(F, 2, 3))
    path = str(tmp_path / f"rot-{processor}.c3d")
    c3dlazy.write(path, pts, point_rate=100.0, rotations=m, rotation_ratio=RATIO,
                  rotation_labels=["pelvis", "thigh", "shank"], processor=processor)
    return path, m


@pytest.mark.parametrize("processor", ["intel", "dec", "mips"])
def test_round_trip(tmp_path, processor: str) -> None:
    path, m = _write(tmp_path, processor)
    for mode in ("strict", "lenient"):
        with c3dlazy.open(path, mode=mode) as f:
            rot = f.rotations
            assert rot.shape == (F * RATIO, R, 4, 4) and rot.ratio == RATIO
            assert rot.labels == ["pelvis", "thigh", "shank"] and rot.rate == 200.0
            got = np.asarray(rot)
            valid = np.isfinite(m).all(axis=(2, 3))
            np.testing.assert_array_equal(np.asarray(rot.valid), valid)
            np.testing.assert_array_equal(got[valid], m.astype(np.float32)[valid])
            assert np.isnan(got[~valid]).all()
            np.testing.assert_array_equal(rot[7:9, 2], m.astype(np.float32)[7:9, 2])
            assert np.isnan(rot.reliability[5, 1]) and rot.reliability[5, 0] == 0.0


def test_layout_matches_the_standard(tmp_path) -> None:
    """17 reals per rotation, column-major matrix then reliability, at ROTATION:DATA_START."""
    path, m = _write(tmp_path)
    data = _read(path)
    with c3dlazy.open(path) as f:
        start = (int(f["ROTATION:DATA_START"]) - 1) * 512
        assert start >= f.layout.data_end
    first = struct.unpack("<17f", data[start:start + 68])
    np.testing.assert_array_equal(first[:16], m[0, 0].T.reshape(-1).astype(np.float32))
    assert first[16] == 0.0
    k = (5 * R + 1) * 68                                   # the invalid one
    assert struct.unpack("<f", data[start + k + 64:start + k + 68])[0] < 0


def test_no_rotation_group(tmp_path) -> None:
    path = str(tmp_path / "plain.c3d")
    c3dlazy.write(path, np.zeros((3, 1, 3)), point_rate=100.0)
    with c3dlazy.open(path) as f:
        assert f.rotations is None


def _patched(path: str, key: str, value: int) -> bytes:
    data = bytearray(_read(path))
    with c3dlazy.open(path) as f:
        at = f.parameters[key].data_offset
    data[at:at + 2] = struct.pack("<h", value)
    return bytes(data)


def test_truncated_section(tmp_path) -> None:
    path, m = _write(tmp_path)
    data = _read(path)
    with c3dlazy.open(path) as f:
        start = (int(f["ROTATION:DATA_START"]) - 1) * 512
    cut = data[:start + 5 * RATIO * R * 68 + 10]            # 5 whole frames and a bit
    with c3dlazy.open(cut, mode="strict") as f, pytest.raises(c3dlazy.C3DError) as ei:
        f.rotations  # noqa: B018
    assert ei.value.code == "ROTATION_TRUNCATED"
    with c3dlazy.open(cut, mode="lenient") as f:
        rot = f.rotations
        assert rot.shape == (5 * RATIO, R, 4, 4)
        valid = np.isfinite(m[:10]).all(axis=(2, 3))
        np.testing.assert_array_equal(np.asarray(rot)[valid], m[:10].astype(np.float32)[valid])
        assert "ROTATION_TRUNCATED" in [d.code for d in f.diagnostics]


def test_overlapping_the_point_data(tmp_path) -> None:
    path, _ = _write(tmp_path)
    with c3dlazy.open(path) as f:
        ds = int(f["POINT:DATA_START"])
    data = _patched(path, "ROTATION:DATA_START", ds)           # on top of the frames
    with c3dlazy.open(data, mode="strict") as f, pytest.raises(c3dlazy.C3DError) as ei:
        f.rotations  # noqa: B018
    assert ei.value.code == "ROTATION_OVERLAP"
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.rotations.shape[0] == 0
        assert "ROTATION_OVERLAP" in [d.code for d in f.diagnostics]


def test_overlapping_the_parameter_section(tmp_path) -> None:
    """ROTATION:DATA_START on the parameter section's own block: its records would be read
    as rotations. Strict raises, lenient keeps no frame; with the header's data start,
    where the parameters end, the section is accepted again (a control)."""
    path, _ = _write(tmp_path)
    with c3dlazy.open(path) as f:
        pb = f.header.parameter_block
    data = _patched(path, "ROTATION:DATA_START", pb)
    with c3dlazy.open(data, mode="strict") as f, pytest.raises(c3dlazy.C3DError) as ei:
        f.rotations  # noqa: B018
    assert ei.value.code == "ROTATION_OVERLAP"
    assert "parameter section" in str(ei.value)
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.rotations.shape[0] == 0
        assert "ROTATION_OVERLAP" in [d.code for d in f.diagnostics]
    with c3dlazy.open(path, mode="strict") as f:
        assert f.rotations.shape[0] > 0


def test_data_start_in_the_header(tmp_path) -> None:
    path, _ = _write(tmp_path)
    data = _patched(path, "ROTATION:DATA_START", 1)
    with c3dlazy.open(data, mode="strict") as f, pytest.raises(c3dlazy.C3DError) as ei:
        f.rotations  # noqa: B018
    assert ei.value.code == "ROTATION_INVALID"
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.rotations.shape[1] == 0


def test_hostile_counts_are_bounded(tmp_path) -> None:
    path, _ = _write(tmp_path)
    data = _patched(path, "ROTATION:USED", -1)                  # 65535 rotations per frame
    with c3dlazy.open(data, mode="lenient") as f:
        rot = f.rotations
        assert rot.shape[0] == 0                                 # no frame fits the file
        assert np.asarray(rot).size == 0


# -- the section after the frames is no trailing bytes (C3D-FORMAT.md 5.6) ------------------
# Long enough that a PushReader parses the parameters before the frames have arrived (the
# parameter window is 255 blocks), so the frame feed sees the bytes after the frames; the
# frames and the section both end inside a block (their padding is not empty).
LONG_F, LONG_P = 1999, 2


def _long_capture() -> tuple[np.ndarray, np.ndarray]:
    """The rotations and points of the long file."""
    rng = np.random.default_rng(1)
    m = rng.normal(size=(LONG_F * RATIO, R, 4, 4))
    return m, rng.normal(size=(LONG_F, LONG_P, 3))


def _long_file(tmp_path) -> tuple[bytes, dict[str, int]]:
    """A float file with a rotation section after the frames, and where its parts lie,
    from the format's rules: D = (data start - 1) x 512, FB = 4 P x 4 bytes, a rotation is
    17 reals, the section starts at block ROTATION:DATA_START and is padded to a block."""
    m, pts = _long_capture()
    path = str(tmp_path / "rot-long.c3d")
    c3dlazy.write(path, pts, point_rate=100.0, rotations=m, rotation_ratio=RATIO,
                  storage="float")
    data = _read(path)
    d = (struct.unpack("<H", data[16:18])[0] - 1) * 512          # header word 9
    with c3dlazy.open(data) as f:
        rs = (int(f["ROTATION:DATA_START"]) - 1) * 512
    g = {"data_end": d + LONG_F * 4 * LONG_P * 4, "rot_start": rs,
         "rot_end": rs + LONG_F * RATIO * R * 17 * 4}
    g["data_pad_end"] = -(-g["data_end"] // 512) * 512
    g["rot_pad_end"] = -(-g["rot_end"] // 512) * 512
    # premises: the section follows the frames, both end mid-block, the writer pads the
    # section to a block, and the file is larger than the push parser's parameter window
    assert g["data_end"] % 512 and g["rot_end"] % 512
    assert g["data_end"] <= g["rot_start"] and len(data) == g["rot_pad_end"] > 256 * 512
    return data, g


def _trailing(monkeypatch, run) -> list[tuple[int, int | None, str]]:
    """(raw, offset, message) of each TRAILING_BYTES ``run()`` reports (the offset is kept
    by the report only for strict-mode errors, so it is seen here)."""
    seen: list[tuple[int, int | None, str]] = []
    original = c3dlazy.errors.Diagnostics.report

    def spy(self, code, where, message, **kw):
        if code == "TRAILING_BYTES":
            seen.append((kw.get("raw"), kw.get("offset"), message))
        return original(self, code, where, message, **kw)
    with monkeypatch.context() as mp:
        mp.setattr(c3dlazy.errors.Diagnostics, "report", spy)
        run()
    return seen


def _by_open(data: bytes, mode: str = "lenient") -> None:
    with c3dlazy.open(data, mode=mode) as f:
        assert f.rotations.shape[0] == LONG_F * RATIO      # the whole section is read


def _by_push(data: bytes, size: int | None = None, piece: int = 3000) -> None:
    r = c3dlazy.PushReader(size=size)
    frames = 0
    for i in range(0, len(data), piece):
        frames += sum(len(c) for c in r.feed(data[i:i + piece]))
    frames += sum(len(c) for c in r.close())
    assert frames == LONG_F


def _every_path(data: bytes):
    yield "open lenient", lambda: _by_open(data)
    yield "open strict", lambda: _by_open(data, "strict")
    yield "push", lambda: _by_push(data)
    yield "push 7-byte pieces", lambda: _by_push(data, piece=7)
    yield "push with size", lambda: _by_push(data, len(data))


def test_section_after_the_frames_is_no_trailing_bytes(tmp_path, monkeypatch) -> None:
    data, _ = _long_file(tmp_path)
    for what, run in _every_path(data):
        assert _trailing(monkeypatch, run) == [], what


def test_bytes_after_the_section_are_trailing_bytes(tmp_path, monkeypatch) -> None:
    """1000 bytes after the section's block padding: reported, from the padded end."""
    data, g = _long_file(tmp_path)
    data += b"\x07" * 1000
    for what, run in _every_path(data):
        got = [(raw, at) for raw, at, _ in _trailing(monkeypatch, run)]
        assert got == [(1000, g["rot_pad_end"])], what


def test_non_zero_padding_is_still_reported(tmp_path, monkeypatch) -> None:
    """Non-zero bytes in the frames' block padding (before the section) and in the
    section's own padding: each padding is named once, with its length and start."""
    data, g = _long_file(tmp_path)
    raw = bytearray(data)
    raw[g["data_pad_end"] - 1] = 1
    raw[g["rot_pad_end"] - 2] = 2
    want = [(g["data_pad_end"] - g["data_end"], g["data_end"]),
            (g["rot_pad_end"] - g["rot_end"], g["rot_end"])]
    for what, run in _every_path(bytes(raw)):
        got = _trailing(monkeypatch, run)
        assert [(n, at) for n, at, _ in got] == want, what
        assert all("1 non-zero bytes" in msg for *_, msg in got), what


def test_truncated_section_keeps_its_reports(tmp_path, monkeypatch) -> None:
    """A section cut short is no section the trailing-bytes rule measures from: the
    bytes after the frames' padding are reported as for a file without it, and reading
    the section reports ROTATION_TRUNCATED as before."""
    data, g = _long_file(tmp_path)
    cut = data[:g["rot_end"] - 100]
    want = [(len(cut) - g["data_pad_end"], g["data_pad_end"])]
    for what, run in (("open", lambda: c3dlazy.open(cut).close()),
                      ("push", lambda: _by_push(cut))):
        assert [(n, at) for n, at, _ in _trailing(monkeypatch, run)] == want, what
    with c3dlazy.open(cut, mode="lenient") as f:
        assert f.rotations.shape[0] < LONG_F * RATIO
        assert "ROTATION_TRUNCATED" in [d.code for d in f.diagnostics]


def rotation_case(tmp_path, case: str) -> tuple[bytes, list[int]]:
    """The long file of one case and the TRAILING_BYTES counts the format gives it (for
    the push equality tests): ``plain``, 1000 ``bytes after`` the section's padding, a
    ``non-zero padding`` byte after the section, the section ``cut`` short."""
    data, g = _long_file(tmp_path)
    if case == "plain":
        return data, []
    if case == "bytes after":
        return data + b"\x07" * 1000, [1000]
    if case == "non-zero padding":
        at = g["rot_end"]
        return data[:at] + b"\x01" + data[at + 1:], [g["rot_pad_end"] - at]
    assert case == "cut"
    cut = data[:g["rot_end"] - 100]
    return cut, [len(cut) - g["data_pad_end"]]


# -- a count taken from the size ends where the section starts (C3D-FORMAT.md 5.6, 6.3) ------

def _u16_at(data: bytearray, at: int, *values: int) -> None:
    data[at:at + 2 * len(values)] = struct.pack(f"<{len(values)}H", *values)


def count_from_size_case(tmp_path, how: str) -> tuple[bytes, dict[str, int]]:
    """The long file with no usable stated frame count, so the count comes from the size:
    ``saturated`` is ezc3d's long-capture encoding (POINT:FRAMES = -1, header last frame
    65535; the TRIAL range made invalid: end 0 before start 1), ``truncated`` states 30000
    frames everywhere (none fits), ``none stated`` has no count at all (POINT:FRAMES typed
    char, header frames 0..0, the TRIAL range invalid). Returns the bytes and, from the
    format's rules, the whole frames before the section (block padding included) and the
    frame bytes."""
    data, g = _long_file(tmp_path)
    raw = bytearray(data)
    with c3dlazy.open(data) as f:
        at = {k: f.parameters[k].data_offset for k in ("POINT:FRAMES", "TRIAL:ACTUAL_END_FIELD")}
    n = {"saturated": 65535, "truncated": 30000, "none stated": 0}[how]
    _u16_at(raw, at["POINT:FRAMES"], n)                    # 0xFFFF is -1 signed
    _u16_at(raw, 6, 0 if n == 0 else 1, n)                 # header words 4-5: first, last
    _u16_at(raw, at["TRIAL:ACTUAL_END_FIELD"], n if how == "truncated" else 0, 0)
    if how == "none stated":
        raw[at["POINT:FRAMES"] - 2] = 0xFF                 # type byte of a scalar: -1, char
    fb = LONG_P * 4 * 4
    d = g["data_end"] - LONG_F * fb
    return bytes(raw), {"before": (g["rot_start"] - d) // fb, "fb": fb, **g}


@pytest.mark.parametrize("how, code", [("saturated", "FRAMES_SATURATED"),
                                       ("truncated", "TRUNCATED"),
                                       ("none stated", "FRAMES_FROM_SIZE")])
def test_count_from_the_size_ends_at_the_rotation_section(tmp_path, monkeypatch, how: str,
                                                          code: str) -> None:
    """No usable stated count: the frames are those before the rotation section (its
    bytes are no frames), less the zero frames of the block padding before it."""
    data, g = count_from_size_case(tmp_path, how)
    assert g["before"] > LONG_F                       # premise: padding frames to drop
    _, pts = _long_capture()
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.frame_count == LONG_F
        np.testing.assert_array_equal(np.asarray(f.points), pts.astype(np.float32))
        assert f.rotations.shape[0] == LONG_F * RATIO
        assert f.interpretation["frame_count_source"].startswith("file size")
        by_code = {d.code: d for d in f.diagnostics}
        # TRUNCATED names the whole frames held, BLOCK_PADDING the padding among them
        assert by_code[code].chosen == (g["before"] if how == "truncated" else LONG_F)
        assert (by_code["BLOCK_PADDING"].raw, by_code["BLOCK_PADDING"].chosen) == \
            (g["before"], LONG_F)
        assert "rotation section" in by_code[code].message
    assert _trailing(monkeypatch, lambda: c3dlazy.open(data, mode="lenient").close()) == []
