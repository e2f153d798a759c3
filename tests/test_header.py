"""Header (block 1) and processor byte: C3D-FORMAT.md 1.2, 1.3, 2, 3.1, 4 and checklist
9.2 #1-#5, #30 (header reals) and #31, on hand-built byte strings and the spec's test vectors."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from conftest import (
    BLOCK,
    build_c3d,
    corpus_path,
    enc_real,
    group_record,
    int_param,
    real_param,
    requires_corpus,
)

import c3dlazy

MODES = ("strict", "lenient")


def codes(f: c3dlazy.C3DFile) -> list[str]:
    return [d.code for d in f.diagnostics]


def simple(fmt: str = "intel", **kw) -> bytes:
    recs = [group_record("POINT", 1, "points", fmt=fmt), real_param("RATE", 1, 50.0, fmt),
            int_param("USED", 1, 0, fmt)]
    return build_c3d(recs, fmt=fmt, **kw)


# --------------------------------------------------------------------------- 2.1 layout
@pytest.mark.parametrize("fmt", ["intel", "dec", "mips"])
@pytest.mark.parametrize("mode", MODES)
def test_header_words_decode_in_every_format(fmt: str, mode: str) -> None:
    # 493 integer frames of 4*3 + 8 words, so that the layout (not under test) is consistent
    data = simple(fmt, points=3, analog=8, first=63, last=555, gap=10, scale=0.25,
                  samples=4, rate=120.0, event_key=12345, data=bytes(493 * 20 * 2))
    with c3dlazy.open(data, mode=mode) as f:
        h = f.header
        assert f.processor == h.processor == fmt
        assert (h.parameter_block, h.key) == (2, 0x50)
        assert (h.point_count, h.analog_per_frame, h.first_frame, h.last_frame, h.max_gap) == \
            (3, 8, 63, 555, 10)
        assert h.scale == pytest.approx(0.25) and h.frame_rate == pytest.approx(120.0)
        assert h.data_start == 3 and h.analog_samples_per_frame == 4
        assert h.event_label_key == 12345 and h.long_event_labels


@pytest.mark.parametrize("fmt", ["intel", "dec", "mips"])
def test_header_words_are_unsigned(fmt: str) -> None:
    # 2.3: every header integer is read as uint16 (negative as int16 = unsigned-file hint)
    data = simple(fmt, first=40000, last=65535, gap=32768)
    with c3dlazy.open(data, mode="lenient") as f:
        assert (f.header.first_frame, f.header.last_frame, f.header.max_gap) == \
            (40000, 65535, 32768)


@requires_corpus
@pytest.mark.parametrize("name,proc", [("Eb015pi.c3d", "intel"), ("Eb015si.c3d", "mips"),
                                       ("Eb015vi.c3d", "dec")])
def test_spec_test_vector_eb015(name: str, proc: str) -> None:
    path = corpus_path(f"c3d.org/sample_01/{name}")
    raw = path.read_bytes()[:24]
    if proc == "intel":   # the bytes quoted in C3D-FORMAT.md 2.1
        assert raw.hex(" ") == ("02 50 1a 00 40 00 01 00 c2 01 0a 00 ab aa aa 3d 0b 00 04 00 "
                                "00 00 48 42")
    if proc == "dec":
        assert raw[12:16] == bytes.fromhex("aa3eabaa") and raw[20:24] == bytes.fromhex("48430000")
    with c3dlazy.open(path, mode="strict") as f:
        h = f.header
        assert f.processor == proc
        assert (h.parameter_block, h.point_count, h.analog_per_frame, h.first_frame,
                h.last_frame, h.max_gap, h.data_start, h.analog_samples_per_frame) == \
            (2, 26, 64, 1, 450, 10, 11, 4)
        assert h.scale == pytest.approx(0.0833333, rel=1e-6)
        assert h.frame_rate == 50.0


# --------------------------------------------------------------------------- 9.2 #1 / #2
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("data", [b"", b"\x02", b"\x02\x50", b"\x02\x50" + bytes(300),
                                  b"\x02\x50" + bytes(509)])
def test_file_smaller_than_a_header(mode: str, data: bytes) -> None:
    # 9.2 #1: size >= 512, else FILE_TOO_SMALL in both modes (nothing to read)
    with pytest.raises(c3dlazy.C3DError) as info:
        c3dlazy.open(data, mode=mode)
    assert info.value.code == "FILE_TOO_SMALL"


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("key", [0x00, 0x49, 0x51, 0xFF])
def test_key_byte_not_0x50_is_not_c3d(mode: str, key: int) -> None:
    data = bytearray(simple())
    data[1] = key
    with pytest.raises(c3dlazy.NotC3DError) as info:
        c3dlazy.open(bytes(data), mode=mode)
    assert info.value.code == "NOT_C3D"


# --------------------------------------------------------------------------- 9.2 #3
@pytest.mark.parametrize("pb", [0, 1, 3, 200])
def test_parameter_pointer_invalid(pb: int) -> None:
    # 0 invalid, 1 = the header itself, 3 / 200: (pb-1)*512 + 4 > size (1024 bytes)
    data = bytearray(simple())
    data[0] = pb
    with pytest.raises(c3dlazy.InvalidHeaderError) as info:
        c3dlazy.open(bytes(data), mode="strict")
    assert info.value.code == "PARAM_POINTER_INVALID"
    # lenient: header-only mode, no parameters, the header still decodes
    with c3dlazy.open(bytes(data), mode="lenient") as f:
        assert "PARAM_POINTER_INVALID" in codes(f)
        assert len(f.parameters) == 0 and len(f.groups) == 0
        assert f.header.frame_rate == 50.0 and f.header.parameter_block == pb


def test_parameter_pointer_needs_four_bytes() -> None:
    # the pointer is valid only if the 4-byte section header exists: (pb-1)*512 + 4 <= size
    data = simple() + bytes(BLOCK) + b"\x00\x50\x01"   # block 4 holds only 3 bytes
    data = bytearray(data)
    data[0] = 4
    with pytest.raises(c3dlazy.InvalidHeaderError) as info:
        c3dlazy.open(bytes(data), mode="strict")
    assert info.value.code == "PARAM_POINTER_INVALID"
    data += b"\x54"   # now 4 bytes: an empty Intel section (first record byte missing)
    with c3dlazy.open(bytes(data), mode="lenient") as f:
        assert "PARAM_POINTER_INVALID" not in codes(f)
        assert f.processor == "intel" and len(f.parameters) == 0


def test_parameter_section_not_at_block_2() -> None:
    # 1.1: the section is found through the pointer, never assumed adjacent
    recs = [group_record("POINT", 1, "x"), real_param("RATE", 1, 25.0)]
    data = build_c3d(recs, pb=5, rate=25.0)
    assert data[4 * BLOCK + 3] == 84
    with c3dlazy.open(data, mode="strict") as f:
        assert f.header.parameter_block == 5 and f.header.data_start == 6
        assert f["POINT:RATE"] == 25.0


# --------------------------------------------------------------------------- 9.2 #4
@pytest.mark.parametrize("fmt", ["intel", "dec", "mips"])
@pytest.mark.parametrize("proc", [0, 83, 87, 255])
def test_processor_byte_invalid(fmt: str, proc: int) -> None:
    data = simple(fmt, proc=proc, points=5, scale=-0.5, rate=60.0)
    with pytest.raises(c3dlazy.InvalidHeaderError) as info:
        c3dlazy.open(data, mode="strict")
    assert info.value.code == "PROC_UNKNOWN"
    # lenient: the plausible reading of the header wins (3.1) and the guess is reported
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.processor == fmt
        assert {"PROC_UNKNOWN", "PROC_GUESSED"} <= set(codes(f))
        guess = next(d for d in f.diagnostics if d.code == "PROC_GUESSED")
        assert guess.raw == proc and guess.chosen == fmt
        assert f.header.frame_rate == 60.0 and f.header.point_count == 5
        assert f["POINT:RATE"] == 50.0


@requires_corpus
def test_simple_c3d_processor_zero() -> None:
    # misc/simple.c3d: processor byte 0 and every other field zero -> an empty file
    path = corpus_path("misc/simple.c3d")
    with pytest.raises(c3dlazy.InvalidHeaderError):
        c3dlazy.open(path, mode="strict")
    with c3dlazy.open(path, mode="lenient") as f:
        assert "PROC_GUESSED" in codes(f)
        assert len(f.parameters) == 0 and f.point_count == 0


# --------------------------------------------------------------------------- 9.2 #5
@pytest.mark.parametrize("mode", MODES)
def test_block_count_short_is_a_warning(mode: str) -> None:
    # 3.1: the block count is a soft hint; records beyond it are read and reported
    recs = [group_record("POINT", 1, "x" * 200)] + \
        [real_param(f"R{i}", 1, float(i), desc="d" * 100) for i in range(10)]
    data = build_c3d(recs, block_count=1)
    with c3dlazy.open(data, mode=mode) as f:
        assert "PARAM_BLOCK_COUNT_SHORT" in codes(f)
        assert f["POINT:R9"] == 9.0


@pytest.mark.parametrize("mode", MODES)
def test_block_count_overlapping_data_is_a_warning(mode: str) -> None:
    data = build_c3d([group_record("POINT", 1), real_param("RATE", 1, 50.0)], block_count=5)
    with c3dlazy.open(data, mode=mode) as f:
        assert f.header.data_start == 3
        assert "PARAM_BLOCK_COUNT_OVERLAPS_DATA" in codes(f)
        assert f["POINT:RATE"] == 50.0


# --------------------------------------------------------------------------- 2.2 / 9.2 #31
@pytest.mark.parametrize("fmt", ["intel", "dec", "mips"])
def test_header_events(fmt: str) -> None:
    events = [("RHS", 0.5, 1), (" TE0", 1.25, 0), ("L\0\0\0", 2.0, 1)]
    with c3dlazy.open(simple(fmt, events=events), mode="strict") as f:
        ev = f.header.events
        assert f.header.event_count == 3
        # labels: trailing blanks/NULs trimmed, leading spaces kept
        assert [e.label for e in ev] == ["RHS", " TE0", "L"]
        assert [e.time for e in ev] == [0.5, 1.25, 2.0]
        assert [e.display for e in ev] == [True, False, True]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("count", [19, 1000, 65535])
def test_header_event_count_clamped_to_18(mode: str, count: int) -> None:
    events = [(f"E{i}", float(i), 1) for i in range(18)]
    with c3dlazy.open(simple(events=events, event_count=count), mode=mode) as f:
        assert f.header.event_count == count         # the stored word
        assert len(f.header.events) == 18            # clamped (strict: clamp + warn)
        assert [e.label for e in f.header.events] == [f"E{i}" for i in range(18)]
        assert "HEADER_EVENTS_CLAMPED" in codes(f)


# --------------------------------------------------------------------------- 4.2 / 9.2 #30
@pytest.mark.parametrize("where", ["scale", "rate"])
def test_dec_reserved_operand_in_header_real(where: str) -> None:
    reserved = bytes([0x00, 0x80, 0x12, 0x34])   # e == 0, s == 1
    kw = {"raw_scale": reserved} if where == "scale" else {"raw_rate": reserved}
    data = simple("dec", **kw)
    with pytest.raises(c3dlazy.InvalidHeaderError) as info:
        c3dlazy.open(data, mode="strict")
    assert info.value.code == "DEC_RESERVED_OPERAND"
    with c3dlazy.open(data, mode="lenient") as f:
        assert "DEC_RESERVED_OPERAND" in codes(f)
        assert math.isnan(f.header.scale if where == "scale" else f.header.frame_rate)


def test_dec_dirty_zero_is_zero() -> None:
    # e == 0, s == 0 with a non-zero fraction is 0.0 (4.2), never -1.7e38 (py-c3d's bug)
    data = simple("dec", raw_rate=bytes([0x12, 0x00, 0x34, 0x56]))
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.header.frame_rate == 0.0 and not np.signbit(f.header.frame_rate)


@pytest.mark.parametrize("value,intel,mips,dec", [
    (50.0, "00004842", "42480000", "48430000"),
    (0.0833333, "abaaaa3d", "3daaaaab", "aa3eabaa"),
    (2.72, "7b142e40", "402e147b", "2e417b14"),
    (1.0, "0000803f", "3f800000", "80400000"),
    (-1.0, "000080bf", "bf800000", "80c00000"),
])
def test_real_test_vectors_4_2(value: float, intel: str, mips: str, dec: str) -> None:
    # the test vectors of C3D-FORMAT.md 4.2, stored as header word 11-12 (frame rate)
    for fmt, hexbytes in (("intel", intel), ("mips", mips), ("dec", dec)):
        data = simple(fmt, raw_rate=bytes.fromhex(hexbytes))
        with c3dlazy.open(data, mode="lenient") as f:
            assert f.header.frame_rate == pytest.approx(value, rel=1e-6), fmt
    # the test builder agrees with the spec
    assert enc_real(struct.unpack("<f", bytes.fromhex(intel))[0], "dec").hex() == dec


def test_header_block_is_read_by_word_not_assumed() -> None:
    # reserved words (13-147, 152, 198, 235-256) hold garbage in real files: ignored
    data = bytearray(simple())
    for lo, hi in ((24, 294), (302, 304), (394, 396), (468, 512)):
        data[lo:hi] = bytes([0xA5]) * (hi - lo)
    with c3dlazy.open(bytes(data), mode="strict") as f:
        assert f.header.frame_rate == 50.0 and f.header.events == ()
