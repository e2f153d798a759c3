"""The parameter section: the record walk of C3D-FORMAT.md 3.12, the record rules of 3.2-3.11
and checklist 9.2 #6-#18 and #37, each on a small hand-built file, in strict mode (raises the
right C3DError subclass and code, or only warns where the spec says so) and in lenient mode
(recovers; the diagnostic code is recorded)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import (
    BLOCK,
    build_c3d,
    char_data,
    enc_i16,
    enc_real,
    group_record,
    int_param,
    param_record,
    real_param,
)

import c3dlazy
from c3dlazy.errors import Diagnostics
from c3dlazy.limits import Limits
from c3dlazy.numbers import INTEL
from c3dlazy.parameters import walk_records

MODES = ("strict", "lenient")


def codes(f: c3dlazy.C3DFile) -> list[str]:
    return [d.code for d in f.diagnostics]


def errors(f: c3dlazy.C3DFile) -> list[str]:
    return [d.code for d in f.diagnostics if d.severity is c3dlazy.Severity.ERROR]


G1 = group_record("POINT", 1, "3-D point parameters")
G2 = group_record("ANALOG", 2, "analog parameters")


def A(**kw) -> bytes:
    return int_param("A", 1, 11, desc="first", **kw)


def B(**kw) -> bytes:
    return int_param("B", 1, 22, desc="after", **kw)


def keys(f: c3dlazy.C3DFile) -> set[str]:
    return set(f.parameters)


def open_both(data: bytes, **kw):
    """(strict file or the exception it raised, lenient file)."""
    try:
        strict = c3dlazy.open(data, mode="strict", **kw)
    except c3dlazy.C3DError as exc:
        strict = exc
    return strict, c3dlazy.open(data, mode="lenient", **kw)


def swap_offset(rec: bytes) -> bytes:
    n = abs(rec[0] - 256 if rec[0] >= 128 else rec[0])
    pos = 2 + n
    return rec[:pos] + bytes([rec[pos + 1], rec[pos]]) + rec[pos + 2:]


def set_offset(rec: bytes, off: int, fmt: str = "intel") -> bytes:
    n = abs(rec[0] - 256 if rec[0] >= 128 else rec[0])
    pos = 2 + n
    return rec[:pos] + enc_i16(off, fmt) + rec[pos + 2:]


# --------------------------------------------------------------------------- normal records
@pytest.mark.parametrize("fmt", ["intel", "dec", "mips"])
def test_values_and_fields_in_every_format(fmt: str) -> None:
    recs = [
        group_record("POINT", 1, "3-D point parameters", fmt=fmt),
        param_record("LABELS", 1, -1, (4, 3), char_data(["RFT1", "LA", " X"], 4), "Point labels",
                     fmt=fmt),
        param_record("X_SCREEN", 1, -1, (2,), b"+Y", fmt=fmt),
        param_record("C", 1, -1, (), b"Q", fmt=fmt),
        param_record("GRID", 1, 2, (2, 3), b"".join(enc_i16(v, fmt) for v in range(1, 7)),
                     fmt=fmt),
        param_record("R", 1, 4, (3,), b"".join(enc_real(v, fmt) for v in (1.0, -2.5, 50.0)),
                     fmt=fmt),
        param_record("BYTES", 1, 1, (3,), bytes([1, 0x80, 0xFF]), fmt=fmt),
        real_param("RATE", 1, 50.0, fmt, desc="* rate"),
        param_record("TG", 1, -1, (2, 2, 2), char_data(["ab", "cd", "ef", "gh"], 2), fmt=fmt),
    ]
    with c3dlazy.open(build_c3d(recs, fmt=fmt), mode="strict") as f:
        assert errors(f) == []
        g = f.groups["POINT"]
        assert (g.name, g.id, g.description, g.locked) == ("POINT", 1, "3-D point parameters",
                                                           False)
        lab = f.parameters["POINT:LABELS"]
        assert (lab.type, lab.type_code, lab.dims, lab.description) == ("char", -1, (4, 3),
                                                                        "Point labels")
        # 3.9: trailing blanks dropped, leading kept; [L, N] -> list of N strings
        assert lab.value == ["RFT1", "LA", " X"]
        assert f["POINT:X_SCREEN"] == "+Y"            # [L] -> one string
        assert f["POINT:C"] == "Q"                    # d = 0 -> one character
        grid = f["POINT:GRID"]                        # 3.8: column-major
        assert grid.shape == (2, 3) and grid[1, 0] == 2 and grid[0, 1] == 3
        assert np.ravel(grid, order="F").tolist() == [1, 2, 3, 4, 5, 6]
        assert f["POINT:R"].tolist() == [1.0, -2.5, 50.0]
        by = f.parameters["POINT:BYTES"]              # 3.7: signed, unsigned view exposed
        assert by.value.tolist() == [1, -128, -1] and by.unsigned.tolist() == [1, 128, 255]
        rate = f["POINT:RATE"]
        assert np.ndim(rate) == 0 and rate == 50.0
        assert f.parameters["POINT:RATE"].description == "* rate"
        # [L, N, M] -> flat list in column-major order
        assert f["POINT:TG"] == ["ab", "cd", "ef", "gh"]
        assert f.parameters["POINT:LABELS"].raw == char_data(["RFT1", "LA", " X"], 4)
        # file offset of the record's first byte: section at block 2, 4-byte section header
        assert f.parameters["POINT:LABELS"].offset == BLOCK + 4 + len(recs[0])


def test_lookup_is_case_insensitive_on_full_names() -> None:
    recs = [G1, int_param("MOVIE_DELAY", 1, 1), int_param("MOVIE_ID", 1, 2)]
    for mode in MODES:
        with c3dlazy.open(build_c3d(recs), mode=mode) as f:
            assert f["point:movie_delay"] == 1 and f["POINT:Movie_Id"] == 2
            assert "point:MOVIE_ID" in f.parameters and f.groups["point"].name == "POINT"


# --------------------------------------------------------------------------- 3.6 end of chain
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("terminator", [b"\x00\x00", b"\x00\x01", b"\x00\xff", b"\x05\x00HELLO"])
def test_terminator(mode: str, terminator: bytes) -> None:
    # name length 0, or group id 0, ends the chain; what follows is padding (3.6 rule 1)
    data = build_c3d([G1, A(), terminator, B()])
    with c3dlazy.open(data, mode=mode) as f:
        assert keys(f) == {"POINT:A"} and errors(f) == []


@pytest.mark.parametrize("mode", MODES)
def test_offset_zero_marks_the_last_record(mode: str) -> None:
    # 3.5: offset 0 = last record; its body (value, description) is still parsed
    data = build_c3d([G1, A(), int_param("LAST", 1, 99, desc="the end", offset=0),
                      b"\x01\x01Z" + bytes(10), B()])
    with c3dlazy.open(data, mode=mode) as f:
        assert keys(f) == {"POINT:A", "POINT:LAST"}
        assert f["POINT:LAST"] == 99 and f.parameters["POINT:LAST"].description == "the end"
        assert errors(f) == []


@pytest.mark.parametrize("mode", MODES)
def test_group_record_with_offset_zero(mode: str) -> None:
    # AlbertoINT.c3d: the last record is a group named TERMINATOR with offset 0
    data = build_c3d([G1, A(), group_record("TERMINATOR", 9, offset=0), B()])
    with c3dlazy.open(data, mode=mode) as f:
        assert "TERMINATOR" in f.groups and keys(f) == {"POINT:A"}


# --------------------------------------------------------------------------- 3.12 offsets
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("off", [30000, 32767, 600, -1, -20, -32768, 1, 3, 6])
def test_offset_that_leads_nowhere_falls_back_to_computed_end(mode: str, off: int) -> None:
    # 3.12 (c) / 9.2 #10: past the section, backwards, or inside the record's own fields ->
    # follow the computed end when a record lies there; never backwards; reported.
    # Strict does not raise: the computed end is a plausible record.
    data = build_c3d([G1, set_offset(A(), off), B()])
    with c3dlazy.open(data, mode=mode) as f:
        assert keys(f) == {"POINT:A", "POINT:B"}
        assert f["POINT:A"] == 11 and f.parameters["POINT:A"].description == "first"
        assert f["POINT:B"] == 22
        assert "OFFSET_FALLBACK" in codes(f)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("fmt", ["intel", "mips"])
def test_offset_in_the_wrong_byte_order(mode: str, fmt: str) -> None:
    # sgi_int.c3d: a little-endian offset inside a big-endian file (3.5)
    rec = param_record("LABELS", 1, -1, (4, 40), char_data([f"M{i}" for i in range(40)], 4),
                       desc="labels", fmt=fmt)
    data = build_c3d([group_record("POINT", 1, fmt=fmt), swap_offset(rec),
                      int_param("B", 1, 22, fmt)], fmt=fmt)
    with c3dlazy.open(data, mode=mode) as f:
        assert f["POINT:B"] == 22 and len(f["POINT:LABELS"]) == 40
        d = [d for d in f.diagnostics if d.code == "OFFSET_BYTE_ORDER"]
        assert len(d) == 1 and d[0].chosen == 2 + 4 + 160 + 1 + 6


@pytest.mark.parametrize("mode", MODES)
def test_offset_beyond_natural_end_skips_garbage(mode: str) -> None:
    # 3.12 (b): the offset is the authority for where the next record starts
    rec = int_param("A", 1, 11, desc="first")
    n = len(rec) - (2 + 1)                      # offset field value of the normal record
    rec = set_offset(rec, n + 4) + b"\x07\x00\x7f\x01"
    with c3dlazy.open(build_c3d([G1, rec, B()]), mode=mode) as f:
        assert f["POINT:A"] == 11 and f.parameters["POINT:A"].description == "first"
        assert f["POINT:B"] == 22 and errors(f) == []


@pytest.mark.parametrize("fmt", ["intel", "mips"])
def test_unreconciled_offset(fmt: str) -> None:
    # neither the offset target nor the computed end is a record: strict error; lenient stops
    # and keeps what was read (3.12 (d), 9.2 #10)
    bad = set_offset(int_param("X", 1, 5, fmt, desc="x"), 2000, fmt) + b"\x03\x01\x01\x02"
    data = build_c3d([group_record("POINT", 1, fmt=fmt), int_param("A", 1, 11, fmt), bad,
                      int_param("B", 1, 22, fmt)], fmt=fmt)
    strict, lenient = open_both(data)
    assert isinstance(strict, c3dlazy.InvalidParameterError) and strict.code == "RECORD_INVALID"
    with lenient as f:
        assert "RECORD_INVALID" in codes(f)
        assert "POINT:A" in keys(f) and "POINT:B" not in keys(f)


def test_unreconciled_record_is_kept_and_the_walk_ends_at_its_value() -> None:
    # the record that stops the walk is kept with its value and description, but the walk's
    # end (which the data-overlap checks use) is taken at its value bytes: past them nothing
    # is known to belong to it. Only the Python walk reads this (the compiled one declines).
    bad = set_offset(int_param("X", 1, 5, desc="x"), 2000) + b"\x03\x01\x01\x02"
    data = build_c3d([G1, bad])
    at = data.index(bad)                # X: 2 + 1 (name) + 2 (offset) + 2 (type, 0 dims)
    walk = walk_records(data[BLOCK:], BLOCK, len(data), len(data), INTEL,
                        Diagnostics("lenient"), Limits())
    x = walk.records[-1]
    assert walk.reason == "unreconciled offset" and x.name == "X" and x.offset == at
    assert (x.data_offset, x.data_size, x.desc_offset, x.desc_size) == (at + 7, 2, at + 10, 1)
    assert walk.end == at + 9
    with c3dlazy.open(data, mode="lenient") as f:
        assert f["POINT:X"] == 5 and f.parameters["POINT:X"].description == "x"


# --------------------------------------------------------------------------- 3.5 desc byte
@pytest.mark.parametrize("mode", MODES)
def test_parameter_without_description_length_byte(mode: str) -> None:
    # Facial-Sing.c3d: the offset ends at the value end; the "length" read there is the next
    # record's first byte. Follow the offset, description empty (3.5, 9.2 #15).
    labels = param_record("LABELS", 1, -1, (4, 2), char_data(["HEAD", "TOE"], 4),
                          omit_desc_len=True)
    data = build_c3d([G1, labels, B()])
    with c3dlazy.open(data, mode=mode) as f:
        assert f["POINT:LABELS"] == ["HEAD", "TOE"]
        assert f.parameters["POINT:LABELS"].description == ""
        assert f["POINT:B"] == 22
        assert "DESC_LENGTH_MISSING" in codes(f) and errors(f) == []


@pytest.mark.parametrize("mode", MODES)
def test_group_without_description_length_byte(mode: str) -> None:
    # short-copy.c3d: group records have offset = 2 + description and no length byte;
    # the description is the bytes between the offset field and the target.
    g = group_record("ANALOG", 2, "Analog data", omit_desc_len=True)
    data = build_c3d([g, int_param("USED", 2, 0), G1, A()])
    with c3dlazy.open(data, mode=mode) as f:
        assert keys(f) == {"ANALOG:USED", "POINT:A"}
        assert f.groups["ANALOG"].description == "Analog data"
        assert "DESC_LENGTH_MISSING" in codes(f)


@pytest.mark.parametrize("mode", MODES)
def test_description_length_beyond_offset(mode: str) -> None:
    # 9.2 #15: the description length must end at or before the offset target
    rec = int_param("A", 1, 11, desc="abc", desc_len=200)
    with c3dlazy.open(build_c3d([G1, rec, B()]), mode=mode) as f:
        assert f["POINT:A"] == 11 and f["POINT:B"] == 22
        assert isinstance(f.parameters["POINT:A"].description, str)
        assert "DESC_LENGTH_MISSING" in codes(f) and errors(f) == []


def test_description_length_is_unsigned() -> None:
    # BKINtechnologies.c3d: a 163-byte description (3.4: unsigned)
    text = "d" * 163
    with c3dlazy.open(build_c3d([G1, int_param("A", 1, 11, desc=text), B()]),
                      mode="strict") as f:
        assert f.parameters["POINT:A"].description == text and f["POINT:B"] == 22


# --------------------------------------------------------------------------- 9.2 #14 cuts
def _cut_by_data_start() -> bytes:
    big = param_record("BIG", 1, 4, (150,), bytes(600), desc="cut")
    # one parameter block; the data start (block 3) cuts BIG; the data bytes are non-zero
    return build_c3d([G1, A(), big], param_blocks=1, data=b"\x01\x02" * 2000)


def test_record_cut_by_data_start() -> None:
    data = _cut_by_data_start()
    strict, lenient = open_both(data)
    assert isinstance(strict, c3dlazy.InvalidParameterError)
    assert strict.code == "PARAM_DATA_TRUNCATED"
    with lenient as f:
        # 3.5: stop at the data start, discard the partial record, keep the rest
        assert keys(f) == {"POINT:A"}
        assert "PARAM_DATA_TRUNCATED" in codes(f)


def test_record_cut_by_end_of_file() -> None:
    full = build_c3d([G1, A(), param_record("BIG", 1, 2, (100,), bytes(200))], data_start=0)
    data = full[:BLOCK + 4 + len(G1) + len(A()) + 60]
    strict, lenient = open_both(data)
    assert isinstance(strict, c3dlazy.InvalidParameterError)
    assert strict.code == "PARAM_DATA_TRUNCATED"
    with lenient as f:
        assert keys(f) == {"POINT:A"} and "PARAM_DATA_TRUNCATED" in codes(f)


@pytest.mark.parametrize("dims", [(255, 255, 255), (255,) * 7, (255,) * 16])
def test_huge_dimensions_are_checked_against_the_section(dims) -> None:
    # 9.2 #14: T = |type| x prod(dims) in Python ints, checked before any allocation
    data = build_c3d([G1, A(), param_record("HUGE", 1, 4, dims, b"")])
    strict, lenient = open_both(data)
    assert isinstance(strict, c3dlazy.InvalidParameterError)
    assert strict.code == "PARAM_DATA_TRUNCATED"
    with lenient as f:
        assert keys(f) == {"POINT:A"} and "PARAM_DATA_TRUNCATED" in codes(f)


def test_name_running_past_the_section() -> None:
    # 9.2 #7: name_end + 2 <= hard
    data = build_c3d([G1, A()], terminate=False, data_start=0)[:BLOCK + 4 + len(G1) + len(A())]
    data += b"\x40\x01NAME"     # a 64-byte name, but the file ends after 4 of them
    strict, lenient = open_both(data)
    assert isinstance(strict, c3dlazy.InvalidParameterError)
    with lenient as f:
        assert "POINT:A" in keys(f) and set(errors(f)) & {"RECORD_INVALID", "PARAM_DATA_TRUNCATED"}


# --------------------------------------------------------------------------- 3.10 names
@pytest.mark.parametrize("name", [b"AB\x01C", b"\x00\x00\x00", b"LAB\x7f", b"X\x1f", b"\tTAB"])
def test_control_bytes_in_names(name: bytes) -> None:
    # 9.2 #8: strict error; lenient stops the walk (the bytes are not parameter data)
    bad = param_record(name, 1, 2, (), enc_i16(5))
    strict, lenient = open_both(build_c3d([G1, A(), bad, B()]))
    assert isinstance(strict, c3dlazy.InvalidParameterError) and strict.code == "RECORD_INVALID"
    with lenient as f:
        assert keys(f) == {"POINT:A"} and "RECORD_INVALID" in codes(f)


@pytest.mark.parametrize("mode", MODES)
def test_printable_names_outside_the_charset_are_accepted(mode: str) -> None:
    recs = [G1, int_param("Pelvis Width", 1, 1), int_param("$bodymass", 1, 2),
            int_param("ALt-Colour", 1, 3), int_param("(unused)", 1, 4),
            group_record("21989", 5), int_param("Splines Fitted", 5, 5)]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f["POINT:PELVIS WIDTH"] == 1 and f["point:$BODYMASS"] == 2
        assert f["POINT:alt-colour"] == 3 and f["POINT:(UNUSED)"] == 4
        assert f["21989:SPLINES FITTED"] == 5
        assert f.parameters["POINT:PELVIS WIDTH"].name == "Pelvis Width"   # raw name kept
        assert "NAME_CHARSET" in codes(f) and errors(f) == []


@pytest.mark.parametrize("prefix", [b"\x80\x01", b"\x01\x80"])
def test_name_length_or_group_id_minus_128(prefix: bytes) -> None:
    # 3.2 / 9.2 #7, #9: -128 is invalid for both bytes
    bad = prefix + b"X" + enc_i16(6) + b"\x02\x00" + enc_i16(1) + b"\x00"
    strict, lenient = open_both(build_c3d([G1, A(), bad, B()]))
    assert isinstance(strict, c3dlazy.InvalidParameterError) and strict.code == "RECORD_INVALID"
    with lenient as f:
        assert keys(f) == {"POINT:A"} and "RECORD_INVALID" in codes(f)


@pytest.mark.parametrize("typ", [0, 3, -2, 5, 8, 127, -128])
def test_type_code_invalid(typ: int) -> None:
    # 9.2 #11: strict error; lenient stops (the record cannot be sized)
    bad = param_record("BAD", 1, typ, (1,), b"\x00\x00\x00\x00")
    strict, lenient = open_both(build_c3d([G1, A(), bad, B()]))
    assert isinstance(strict, c3dlazy.InvalidParameterError) and strict.code == "RECORD_INVALID"
    with lenient as f:
        assert keys(f) == {"POINT:A"} and "RECORD_INVALID" in codes(f)


# --------------------------------------------------------------------------- 3.8 dims
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("nd", [8, 12, 16])
def test_more_than_7_dimensions_warns(mode: str, nd: int) -> None:
    # 9.2 #12: warn > 7 (both modes), accept up to 16
    dims = (2,) + (1,) * (nd - 1)
    rec = param_record("MANY", 1, 2, dims, enc_i16(7) + enc_i16(8))
    with c3dlazy.open(build_c3d([G1, rec, B()]), mode=mode) as f:
        v = f["POINT:MANY"]
        assert v.shape == dims and np.ravel(v, order="F").tolist() == [7, 8]
        assert f["POINT:B"] == 22
        assert "PARAM_DIMS_OVER_7" in codes(f) and errors(f) == []


@pytest.mark.parametrize("nd", [17, 100, 255])
def test_more_than_16_dimensions_is_an_error(nd: int) -> None:
    rec = param_record("MANY", 1, 2, (1,) * nd, enc_i16(7))
    strict, lenient = open_both(build_c3d([G1, A(), rec, B()]))
    assert isinstance(strict, c3dlazy.InvalidParameterError) and strict.code == "RECORD_INVALID"
    with lenient as f:
        assert keys(f) == {"POINT:A"} and "RECORD_INVALID" in codes(f)


@pytest.mark.parametrize("mode", MODES)
def test_zero_size_dimensions(mode: str) -> None:
    # 3.8 / 3.9: a 0 dimension means an empty array
    recs = [G1,
            param_record("ZSCALE", 1, 4, (0,), b""),  # not POINT:SCALE: that one must hold a number
            param_record("CORNERS", 1, 4, (3, 4, 0), b""),
            param_record("TIMES", 1, 4, (2, 0), b""),
            param_record("LABELS", 1, -1, (4, 0), b""),
            param_record("EMPTY", 1, -1, (0, 3), b""),
            param_record("NONE", 1, -1, (0, 0), b""),
            param_record("STR0", 1, -1, (0,), b""),
            B()]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f["POINT:ZSCALE"].shape == (0,)
        assert f["POINT:CORNERS"].shape == (3, 4, 0)
        assert f["POINT:TIMES"].shape == (2, 0)
        assert f["POINT:LABELS"] == []
        assert f["POINT:EMPTY"] == ["", "", ""]
        assert f["POINT:NONE"] == []
        assert f["POINT:STR0"] == ""
        assert f["POINT:B"] == 22 and errors(f) == []


# --------------------------------------------------------------------------- 3.11
@pytest.mark.parametrize("mode", MODES)
def test_locked_flag(mode: str) -> None:
    recs = [group_record("POINT", 1, locked=True), int_param("A", 1, 1, locked=True),
            int_param("B", 1, 2), group_record("ANALOG", 2)]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f.groups["POINT"].locked and not f.groups["ANALOG"].locked
        assert f.parameters["POINT:A"].locked and not f.parameters["POINT:B"].locked
        assert f["POINT:A"] == 1   # informational only


@pytest.mark.parametrize("mode", MODES)
def test_orphan_parameters_get_a_synthetic_group(mode: str) -> None:
    # TYPE-2.C3D: parameters with group id 7 and no group 7 record
    recs = [G1, A(), int_param("NAMES", 7, 3), int_param("MARKER_SETS", 7, 4)]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        g = f.groups["__GROUP_7__"]
        assert g.synthetic and g.id == 7 and set(g.parameters) == {"NAMES", "MARKER_SETS"}
        assert f["__GROUP_7__:NAMES"] == 3
        assert "ORPHAN_PARAM" in codes(f) and errors(f) == []


@pytest.mark.parametrize("mode", MODES)
def test_parameter_before_its_group(mode: str) -> None:
    # 3.11: link after collecting all records
    recs = [int_param("USED", 2, 6), G1, A(), G2]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f["ANALOG:USED"] == 6 and f.parameters["ANALOG:USED"].group == "ANALOG"
        assert "__GROUP_2__" not in f.groups and "ORPHAN_PARAM" not in codes(f)


@pytest.mark.parametrize("mode", MODES)
def test_duplicate_group_names_are_merged(mode: str) -> None:
    # bigparlove.c3d: PROCESSING as ids 10 and 11
    recs = [group_record("PROCESSING", 10), real_param("MASS", 10, 74.0),
            group_record("PROCESSING", 11), real_param("HEIGHT", 11, 1.8)]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        g = f.groups["PROCESSING"]
        assert g.ids == [10, 11] and set(g.parameters) == {"MASS", "HEIGHT"}
        assert "DUPLICATE_GROUP" in codes(f) and errors(f) == []


@pytest.mark.parametrize("mode", MODES)
def test_duplicate_group_ids_keep_the_first_name(mode: str) -> None:
    recs = [group_record("FIRST", 3), group_record("SECOND", 3), int_param("X", 3, 1)]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert "FIRST" in f.groups and "SECOND" not in set(f.groups)
        assert f["FIRST:X"] == 1 and "DUPLICATE_GROUP" in codes(f)


@pytest.mark.parametrize("mode", MODES)
def test_duplicate_parameters_last_one_wins(mode: str) -> None:
    recs = [G1, int_param("X", 1, 1), A(), int_param("x", 1, 2), int_param("X ", 1, 3)]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f["POINT:X"] == 3
        dups = f.parameter_index.duplicates
        assert [d.value for d in dups] == [1, 2]
        assert all(d.key == "POINT:X" for d in dups)
        assert codes(f).count("DUPLICATE_PARAM") == 2 and errors(f) == []


# --------------------------------------------------------------------------- 3.10 look-ups
def test_six_character_fallback_is_lenient_only() -> None:
    recs = [G1, int_param("MOVIE_DELAY", 1, 5), group_record("FORCE_PLATFORM", 3),
            int_param("USED", 3, 2)]
    data = build_c3d(recs)
    with c3dlazy.open(data, mode="strict") as f:
        with pytest.raises(c3dlazy.ParameterNotFound):
            f["POINT:MOVIE_X"]
        with pytest.raises(c3dlazy.ParameterNotFound):
            f["FORCE_:USED"]
        assert "POINT:MOVIE_X" not in f.parameters
    with c3dlazy.open(data, mode="lenient") as f:
        assert f["POINT:MOVIE_X"] == 5              # unique six-character match
        assert f["FORCE_:USED"] == 2
        d = [d for d in f.diagnostics if d.code == "NAME_SIX_CHAR_FALLBACK"]
        assert d and d[0].chosen == "POINT:MOVIE_DELAY"


def test_six_character_fallback_needs_a_unique_match() -> None:
    recs = [G1, int_param("MOVIE_DELAY", 1, 5), int_param("MOVIE_ID", 1, 6)]
    with c3dlazy.open(build_c3d(recs), mode="lenient") as f:
        assert f["POINT:MOVIE_ID"] == 6             # the exact name always wins
        with pytest.raises(c3dlazy.ParameterNotFound):
            f["POINT:MOVIE_X"]                      # two candidates: no fallback


# --------------------------------------------------------------------------- 8.1 LABELS2
@pytest.mark.parametrize("mode", MODES)
def test_continuation_labels_are_merged_in_numeric_order(mode: str) -> None:
    names = [f"M{i:03d}" for i in range(270)]
    recs = [G1, int_param("USED", 1, 270), real_param("SCALE", 1, -1.0),
            param_record("LABELS3", 1, -1, (4, 5), char_data(names[265:], 4)),
            param_record("LABELS", 1, -1, (4, 255), char_data(names[:255], 4)),
            param_record("LABELS2", 1, -1, (4, 10), char_data(names[255:265], 4)),
            param_record("LABELS10", 1, -1, (4, 1), char_data(["LAST"], 4))]
    data = build_c3d(recs, points=270, last=1, data=bytes(270 * 16))
    with c3dlazy.open(data, mode=mode) as f:
        merged = f.parameter_index.strings("POINT:LABELS")
        assert merged == [*names, "LAST"]            # LABELS, 2, 3, 10 (numeric, not lexical)
        assert f.point_count == 270 and f.point_labels == names


# --------------------------------------------------------------------------- 3.9 / 9.2 #37
@pytest.mark.parametrize("mode", MODES)
def test_utf8_and_latin1_text(mode: str) -> None:
    recs = [G1,
            param_record("UTF", 1, -1, (8, 1), "Hüfte".encode().ljust(8),
                         desc="Größe".encode()),
            param_record("LAT", 1, -1, (8, 1), "Hüfte".encode("latin-1").ljust(8),
                         desc="Größe".encode("latin-1"))]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f["POINT:UTF"] == ["Hüfte"] and f.parameters["POINT:UTF"].description == "Größe"
        assert "TEXT_LATIN1_FALLBACK" not in codes(f)
        assert f["POINT:LAT"] == ["Hüfte"] and f.parameters["POINT:LAT"].description == "Größe"
        info = [d for d in f.diagnostics if d.code == "TEXT_LATIN1_FALLBACK"]
        assert info and all(d.severity is c3dlazy.Severity.INFO for d in info)


@pytest.mark.parametrize("mode", MODES)
def test_nul_padding_and_garbage_after_nul(mode: str) -> None:
    # MACsample.c3d: POINT:UNITS = "mm\0\0", garbage after the NUL in ANALOG:TYPE
    recs = [G1, param_record("UNITS", 1, -1, (4,), b"mm\0\0"),
            param_record("TYPE", 1, -1, (4, 2), b"AB\0\xffCD  ")]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f["POINT:UNITS"] == "mm" and f["POINT:TYPE"] == ["AB", "CD"]
        assert f.parameters["POINT:UNITS"].raw == b"mm\0\0"


# --------------------------------------------------------------------------- 4.2 DEC reals
def test_dec_reserved_operand_in_a_parameter() -> None:
    # 9.2 #30: error in parameters (strict), NaN + report (lenient)
    rec = param_record("VALS", 1, 4, (3,), enc_real(1.0, "dec") + bytes([0, 0x80, 0, 0]) +
                       enc_real(-2.0, "dec"), fmt="dec")
    data = build_c3d([group_record("POINT", 1, fmt="dec"), rec], fmt="dec")
    with c3dlazy.open(data, mode="strict") as f:
        with pytest.raises(c3dlazy.InvalidParameterError) as info:
            f["POINT:VALS"]
        assert info.value.code == "DEC_RESERVED_OPERAND"
    with c3dlazy.open(data, mode="lenient") as f:
        v = f["POINT:VALS"]
        assert v[0] == 1.0 and np.isnan(v[1]) and v[2] == -2.0
        assert "DEC_RESERVED_OPERAND" in codes(f)


def test_dec_dirty_zero_and_tiny_exponents() -> None:
    # 4.2: e == 0, s == 0 -> +0.0; e == 1, 2 -> IEEE subnormals, exact
    vals = bytes([0x00, 0x00, 0x34, 0x12]) + bytes([0x80, 0x00, 0, 0]) + bytes([0x00, 0x01, 0, 0])
    rec = param_record("VALS", 1, 4, (3,), vals, fmt="dec")
    data = build_c3d([group_record("POINT", 1, fmt="dec"), rec], fmt="dec")
    with c3dlazy.open(data, mode="strict") as f:
        v = f["POINT:VALS"].astype(np.float64)
        assert v[0] == 0.0 and not np.signbit(v[0])
        assert v[1] == 2.0 ** -128          # e = 1, f = 0: 0.5 * 2**(1-128)
        assert v[2] == 2.0 ** -127          # e = 2, f = 0


# --------------------------------------------------------------------------- 9.2 #16 cap
def test_record_count_cap() -> None:
    recs = [G1] + [int_param(f"P{i}", 1, i) for i in range(10)]
    data = build_c3d(recs)
    limits = c3dlazy.Limits(max_parameter_records=4)
    with pytest.raises(c3dlazy.LimitExceededError):
        c3dlazy.open(data, mode="strict", limits=limits)
    with c3dlazy.open(data, mode="lenient", limits=limits) as f:
        assert keys(f) == {"POINT:P0", "POINT:P1", "POINT:P2"}
        assert "LIMIT_PARAMETER_RECORDS" in codes(f)


def test_walk_makes_progress_on_adversarial_offsets() -> None:
    # 9.1 #3: a chain of records whose offsets all point at themselves or backwards terminates
    recs = [G1] + [set_offset(int_param(f"P{i}", 1, i), -(2 + 3 + i)) for i in range(50)]
    for mode in MODES:
        with c3dlazy.open(build_c3d(recs), mode=mode) as f:
            assert len(f.parameters) == 50


# --------------------------------------------------------------------------- 3.12 re-walk
def test_lenient_rewalk_when_point_data_start_is_larger() -> None:
    # 3.12: the walk was cut by the header data start, but POINT:DATA_START (parsed so far)
    # says the records go further: lenient re-walks with the larger limit.
    recs = [G1, int_param("DATA_START", 1, 4), real_param("SCALE", 1, -1.0),
            param_record("BIG", 1, -1, (200, 3), b"x" * 600), B()]
    data = build_c3d(recs, param_blocks=2, data_start=3)
    data = data.ljust(3 * BLOCK, b"\0")
    with pytest.raises(c3dlazy.InvalidParameterError):   # strict: the cut is an error
        c3dlazy.open(data, mode="strict")
    with c3dlazy.open(data, mode="lenient") as f:
        assert "PARAM_REWALK" in codes(f)
        assert {"POINT:BIG", "POINT:B"} <= keys(f)


# --------------------------------------------------------------------------- 9.2 #18
SCALAR_CASES = {
    "char rate": param_record("RATE", 1, -1, (4,), b"50.0"),
    "empty rate": param_record("RATE", 1, 4, (0,), b""),
    "real count": real_param("USED", 1, 2.5),
    "negative real count": real_param("USED", 1, -1.0),
}


@pytest.mark.parametrize("case", sorted(SCALAR_CASES))
def test_scalar_extraction_lenient_falls_back_to_header(case: str) -> None:
    data = build_c3d([G1, SCALAR_CASES[case]], rate=60.0)
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.point_rate == 60.0 and f.point_count == 0
        assert {"PARAM_VALUE_INVALID", "PARAM_TYPE_UNEXPECTED"} & set(codes(f))


@pytest.mark.parametrize("case", sorted(SCALAR_CASES))
def test_scalar_extraction_strict_raises(case: str) -> None:
    data = build_c3d([G1, SCALAR_CASES[case]], rate=60.0)
    with pytest.raises(c3dlazy.C3DError) as info:
        c3dlazy.open(data, mode="strict")
    assert info.value.code in ("PARAM_VALUE_INVALID", "PARAM_TYPE_UNEXPECTED")


# --------------------------------------------------------------------------- severities
@pytest.mark.parametrize("mode", MODES)
def test_empty_section_is_not_reported_as_overrunning_its_block_count(mode: str) -> None:
    # phasespace_sample.c3d: block count 0 and no records -> nothing extends past the count
    with c3dlazy.open(build_c3d([], block_count=0), mode=mode) as f:
        assert len(f.parameters) == 0
        assert "PARAM_BLOCK_COUNT_SHORT" not in codes(f)


@pytest.mark.parametrize("mode,severity", [("strict", c3dlazy.Severity.WARN),
                                           ("lenient", c3dlazy.Severity.INFO)])
def test_name_charset_severity(mode: str, severity) -> None:
    # 3.10 / 9.2 #8: other printable characters -> strict: accept with a warning;
    # lenient: accept with INFO. A name starting with a digit is outside the set too.
    for recs in ([G1, int_param("Pelvis Width", 1, 1)], [group_record("21989", 5), A()]):
        with c3dlazy.open(build_c3d(recs), mode=mode) as f:
            d = [d for d in f.diagnostics if d.code == "NAME_CHARSET"]
            assert len(d) == 1 and d[0].severity is severity


@pytest.mark.parametrize("mode", MODES)
def test_standard_names_are_not_reported(mode: str) -> None:
    recs = [G1, int_param("USED", 1, 0), int_param("Lower_case9", 1, 1)]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert "NAME_CHARSET" not in codes(f)


def test_duplicates_warn_in_strict_mode() -> None:
    # 9.3: duplicates and orphans -> strict: warn
    recs = [G1, int_param("X", 1, 1), int_param("X", 1, 2), int_param("O", 9, 3)]
    with c3dlazy.open(build_c3d(recs), mode="strict") as f:
        sev = {d.code: d.severity for d in f.diagnostics}
        assert sev["DUPLICATE_PARAM"] is c3dlazy.Severity.WARN
        assert sev["ORPHAN_PARAM"] is c3dlazy.Severity.WARN


@pytest.mark.parametrize("mode", MODES)
def test_record_position_needs_two_bytes(mode: str) -> None:
    # 9.2 #6: pos + 2 <= hard; a single trailing byte is not a record (the file ends there)
    data = build_c3d([G1, A()], terminate=False, data_start=0)[:BLOCK + 4 + len(G1) + len(A())]
    with c3dlazy.open(data + b"\x05", mode=mode) as f:
        assert keys(f) == {"POINT:A"} and errors(f) == []


@pytest.mark.parametrize("mode", MODES)
def test_dimensions_are_unsigned_bytes(mode: str) -> None:
    # 9.2 #13: each dimension is 0-255 (200 is not -56)
    recs = [G1, param_record("LONG", 1, -1, (200,), b"x" * 199 + b"y"),
            param_record("WIDE", 1, 1, (3, 130), bytes(range(130)) * 3), B()]
    with c3dlazy.open(build_c3d(recs), mode=mode) as f:
        assert f["POINT:LONG"] == "x" * 199 + "y"
        assert f["POINT:WIDE"].shape == (3, 130) and f["POINT:B"] == 22
