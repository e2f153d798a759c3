"""The compiled parameter walk (``_kernels.walk_records``) gives what the Python walk gives.

The Python walk (:func:`c3dlazy.parameters.walk_records` with the kernels off) is the
reference. The compiled walk reads only sections of regular records and declines the
rest, which the Python walk then reads; either way the result must be the same records,
stop reason and end, and the same diagnostics. Checked on the parameter sections of the
corpus, the fuzz seeds and regressions, mutants of them, and sections broken on purpose
in every way the compiled walk must decline. ``.ci/sanitize-kernels`` runs this file
against the ASan/UBSan builds.
"""

from __future__ import annotations

import dataclasses
import os
import random
from pathlib import Path

import pytest
from conftest import corpus_files

from c3dlazy import _accel
from c3dlazy.errors import Diagnostics
from c3dlazy.header import BLOCK
from c3dlazy.limits import Limits
from c3dlazy.numbers import DEC, INTEL, MIPS
from c3dlazy.parameters import _NAME_OK, ParameterIndex, RecordRef, WalkResult, walk_records
from fuzz import mutate, seeds

needs_kernels = pytest.mark.skipif(not _accel.available() and not os.environ.get("CI"),
                                   reason="c3dlazy._kernels is not built in this install")
pytestmark = needs_kernels

REGRESSIONS = sorted((Path(__file__).resolve().parent.parent / "fuzz" / "regressions").glob("*"))
_FORMATS = {84: INTEL, 85: DEC, 86: MIPS}
DEFAULT = Limits()


def _section(data: bytes) -> tuple | None:
    """The walk's arguments for the parameter section the header points at."""
    if len(data) < BLOCK or data[0] < 2:
        return None
    base = (data[0] - 1) * BLOCK
    if base + 4 > len(data):
        return None
    hard = min(len(data), base + 255 * BLOCK)
    soft = base + BLOCK * data[base + 2]
    return data[base:hard], base, hard, soft, _FORMATS.get(data[base + 3], INTEL)


def _check_links(result: WalkResult, section: bytes, base: int, fmt) -> None:
    """The compiled walk's key table is the one the link builds from these records, given
    exactly when that link has nothing to report (and names follow 3.10)."""
    sink = Diagnostics("lenient", 1000)
    eager = ParameterIndex(dataclasses.replace(result, links=None), section, base, fmt, sink,
                           DEFAULT)
    if result.links is None:
        # the compiled walk read the section and saw a name twice or a parameter of no
        # group: the link reports it (the Python walk leaves names_ok and links unset)
        assert not result.names_ok or list(sink)
        return
    assert result.names_ok and not list(sink), [d.code for d in sink]
    by_key, groups = result.links
    assert by_key == {k: p.record for k, p in eager._params.items()}
    assert list(by_key) == list(eager._params)      # file order, as the link keys them
    assert groups == {g.id: g.name for g in eager._groups.values()}
    assert all(type(k) is str for k in by_key) and all(type(k) is int for k in groups)


def _walk(args: tuple, kernels: bool, limits: Limits = DEFAULT) -> list:
    """The walk's result and diagnostics in both modes, with or without the kernels."""
    section, base, hard, soft, fmt = args
    before = _accel.use_kernels(kernels)
    out = []
    try:
        for mode in ("strict", "lenient"):
            sink = Diagnostics(mode, 1000)
            try:
                result = walk_records(section, base, hard, soft, fmt, sink, limits)
            except Exception as exc:   # strict: the first ERROR raises
                result = (type(exc).__name__, getattr(exc, "code", None), str(exc))
            assert all(type(r) is RecordRef for r in getattr(result, "records", []))
            if isinstance(result, WalkResult):
                # the compiled walk also checks the names (3.10); the Python walk leaves it
                # to the link: the same verdict, or none
                every = all(_NAME_OK(r.name_raw.rstrip(b" ")) for r in result.records)
                assert result.names_ok in (None, every)
                _check_links(result, section, base, fmt)
                result = dataclasses.replace(result, names_ok=None, links=None)
            out.append((result, [(d.code, d.severity, d.where, d.message, d.raw, d.chosen)
                                 for d in sink]))
    finally:
        _accel.use_kernels(before)
    return out


def _same(args: tuple, limits: Limits = DEFAULT) -> None:
    assert _walk(args, True, limits) == _walk(args, False, limits)


def _sources() -> list[bytes]:
    out = [p.read_bytes() for p in corpus_files()]
    out += [data for _, data in sorted(seeds.generated().items())]
    out += [p.read_bytes() for p in REGRESSIONS if p.is_file()]
    return out


SOURCES = _sources()


def test_every_section_walks_the_same():
    regular = 0
    for data in SOURCES:
        args = _section(data)
        if args is None:
            continue
        _same(args)
        section, base, hard, _, fmt = args
        regular += _accel.kernels().walk_records(
            section, base, hard, fmt.byteorder == ">", 10 ** 6, 255, RecordRef, "group",
            "parameter") is not None
    # the compiled walk must actually read the regular sections, not decline everything
    assert regular >= len(corpus_files()) // 2


def test_mutated_sections_walk_the_same():
    rng = random.Random(1414)
    for i in range(3000):
        data = SOURCES[i % len(SOURCES)]
        for _ in range(rng.randint(1, 3)):
            data, _ = mutate.mutate(data, rng)
        args = _section(data)
        if args is not None:
            _same(args)


def _flip_in_records(section: bytes, rng: random.Random) -> bytes:
    """Overwrite one byte of the first records with a value the walk treats apart."""
    b = bytearray(section)
    at = 4 + rng.randrange(min(len(b) - 4, 200))
    b[at] = rng.choice([0, 1, 2, 4, 7, 8, 0x7F, 0x80, 0x81, 0xFE, 0xFF, rng.randrange(256)])
    return bytes(b)


def test_record_fields_broken_one_byte_at_a_time():
    rng = random.Random(7)
    clean = [a for a in (_section(d) for d in SOURCES) if a is not None]
    for i in range(4000):
        section, base, hard, soft, fmt = clean[i % len(clean)]
        _same((_flip_in_records(section, rng), base, hard, soft, fmt))


def _one(records: bytes, fmt: str = "intel", **kw) -> tuple:
    args = _section(seeds.raw_c3d(records, fmt=fmt, **kw))
    assert args is not None
    return args


def _declines(args: tuple, limits: Limits = DEFAULT) -> bool:
    section, base, hard, _, fmt = args
    return _accel.kernels().walk_records(
        section, base, hard, fmt.byteorder == ">", limits.max_parameter_records,
        limits.max_dims, RecordRef, "group", "parameter") is None


GOOD = seeds.group("POINT", 1, b"points") + seeds.param("USED", 1, 2, (), seeds.i16(3))


@pytest.mark.parametrize("fmt", ["intel", "dec", "mips"])
def test_regular_sections_are_read_by_the_compiled_walk(fmt):
    head = seeds.group("POINT", 1, b"points", fmt=fmt) + \
        seeds.param("USED", 1, 2, (), seeds.i16(3, fmt), fmt=fmt)
    for records in (head, head + seeds.param("LABELS", 1, -1, (4, 3), b"ab  cd  ef  ",
                                             b"labels", fmt=fmt)):
        args = _one(records, fmt=fmt)
        assert not _declines(args)
        _same(args)


IRREGULAR = {
    "eight dimensions": seeds.param("BIG", 1, 1, (1,) * 8, b"\x01"),
    "type code 3": seeds.param("ODD", 1, 3, (), b"\x00\x00\x00"),
    "control byte in a name": seeds.param("A\x01B", 1, 2, (), seeds.i16(1)),
    "offset past the record": seeds.param("SKIP", 1, 2, (), seeds.i16(1), offset=40),
    "offset short of the record": seeds.param("SHORT", 1, 2, (), seeds.i16(1), offset=5),
    "name length -128": b"\x80\x01" + b"X" * 128 + b"\x00\x00",
}


@pytest.mark.parametrize("what", sorted(IRREGULAR))
def test_irregular_records_are_left_to_the_python_walk(what):
    args = _one(GOOD + IRREGULAR[what] + seeds.param("AFTER", 1, 2, (), seeds.i16(2)))
    assert _declines(args), what
    _same(args)


def test_limits_are_left_to_the_python_walk():
    args = _one(GOOD + seeds.param("MORE", 1, 2, (1,), seeds.i16(2)))   # 3 records, 1 dim
    assert not _declines(args, Limits(max_parameter_records=4, max_dims=1))
    for limits in (Limits(max_parameter_records=2), Limits(max_dims=0)):
        assert _declines(args, limits)
        _same(args, limits)


def test_records_past_the_declared_blocks_report_the_same():
    # one declared block, records running into the second: reported (INFO) by both walks
    big = seeds.param("LONG", 1, -1, (200, 3), b"x" * 600)
    args = _one(GOOD + big, block_count=1)
    assert not _declines(args)
    _same(args)


def test_sections_cut_anywhere():
    section, base, _, soft, fmt = _one(GOOD + seeds.param("LABELS", 1, -1, (4, 2),
                                                          b"ab  cd  "))
    for cut in range(4, 80):
        _same((section[:cut], base, base + cut, soft, fmt))


@pytest.mark.parametrize("name", ["USED", "used", "A1_B", "USED  ", "1ABC", "_ABC", "A B",
                                  "A-B", "A:B", "ÄBC", "AB\xff", " AB", "A", "Z9", "a_"])
def test_names_are_checked_by_3_10_the_same(name):
    """The compiled walk's name verdict and the link's NAME_CHARSET report agree with the
    Python rule for names the rule treats apart (leading digit or _, blanks, other bytes)."""
    raw = name.encode("latin-1")
    records = GOOD + bytes([len(raw), 1]) + raw + (7).to_bytes(2, "little") + b"\x02\x00" + \
        seeds.i16(5) + b"\x00"
    args = _one(records)
    assert not _declines(args)
    _same(args)
    section, base, hard, soft, fmt = args
    reports = []
    for kernels in (True, False):
        before = _accel.use_kernels(kernels)
        try:
            sink = Diagnostics("lenient", 100)
            walk = walk_records(section, base, hard, soft, fmt, sink, DEFAULT)
            ParameterIndex(walk, section, base, fmt, sink, DEFAULT)
            reports.append([(d.code, d.message) for d in sink])
        finally:
            _accel.use_kernels(before)
    assert reports[0] == reports[1]
    follows = _NAME_OK(raw.rstrip(b" ")) is not None
    assert any(code == "NAME_CHARSET" for code, _ in reports[0]) == (not follows)


def _links(records: bytes) -> tuple | None:
    section, base, hard, _, _ = args = _one(records)
    assert not _declines(args)
    _same(args)                 # checks the table against the link (_check_links)
    return _accel.kernels().walk_records(section, base, hard, False, 10 ** 6, 255, RecordRef,
                                         "group", "parameter")[4]


def test_link_table_keys_as_the_link_does():
    """Upper case, trailing blanks dropped, the parameter's group by id wherever the group
    record stands (here after its parameters)."""
    records = seeds.param("used  ", 2, 2, (), seeds.i16(3)) + \
        seeds.group("Point ", 2, b"points") + seeds.param("Rate", 2, 4, (), seeds.real(50.0))
    by_key, groups = _links(records)
    assert list(by_key) == ["POINT:USED", "POINT:RATE"]
    assert by_key["POINT:USED"].name_raw == b"used  " and groups == {2: "Point"}


@pytest.mark.parametrize(("what", "records"), [
    ("group id twice", GOOD + seeds.group("OTHER", 1, b"")),
    ("group name twice", GOOD + seeds.group("point", 2, b"")),
    ("parameter of no group", GOOD + seeds.param("LOST", 3, 2, (), seeds.i16(1))),
    ("key twice", GOOD + seeds.param("used", 1, 2, (), seeds.i16(4))),
    ("name outside 3.10", GOOD + seeds.param("1ST", 1, 2, (), seeds.i16(4))),
])
def test_no_link_table_where_the_link_reports(what, records):
    assert _links(records) is None, what
