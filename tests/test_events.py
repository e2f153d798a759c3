"""f.events: header events (C3D-FORMAT.md 2.2) + EVENT / EVENT_CONTEXT (8.4, 8.5), issue 13.

Expected values come from the corpus expected/*.json (parameter values read by ezc3d and
py-c3d) and from the header bytes decoded here with struct; malformed files are built byte
by byte with fuzz/rawc3d.py.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from conftest import (
    build_c3d,
    char_data,
    corpus_files,
    corpus_id,
    corpus_path,
    enc_i16,
    enc_real,
    expected_for,
    group_record,
    int_param,
    param_record,
    real_param,
    requires_corpus,
)

import c3dlazy

# --------------------------------------------------------------------------- independent decode


def _header_events(data: bytes) -> tuple[list[tuple[str, float, bool]], float]:
    """Header events and the header rate straight from block 1 (2.1, 2.2, 4.2)."""
    pb = data[0]
    at = (pb - 1) * 512 + 3
    proc = data[at] if pb >= 2 and at < len(data) else 84    # no parameter section: Intel
    order = ">" if proc == 86 else "<"

    def real(b: bytes) -> float:
        if proc == 85:            # VAX F: swap the 16-bit halves, IEEE value / 4
            return struct.unpack("<f", b[2:4] + b[0:2])[0] / 4.0 if any(b) else 0.0
        return struct.unpack(order + "f", b)[0]

    n = min(struct.unpack(order + "H", data[300:302])[0], 18)
    out = []
    for i in range(n):
        label = data[396 + 4 * i:400 + 4 * i].split(b"\0", 1)[0].decode("latin-1").rstrip(" ")
        out.append((label, real(data[304 + 4 * i:308 + 4 * i]), data[376 + i] != 0))
    return out, real(data[20:24])


def _group(exp: dict, name: str) -> dict[str, dict] | None:
    for g in exp["parameters"]["groups"]:
        if g["name"] == name:
            return {p["name"]: p for p in g["parameters"]}
    return None


def _f(v) -> float:
    return float(v.replace("Infinity", "inf")) if isinstance(v, str) else float(v)


def _files_with_events() -> list:
    out = []
    for p in corpus_files():
        exp = expected_for(p)
        hdr, _ = _header_events(p.read_bytes()[:256 * 512])
        if hdr or (exp is not None and _group(exp, "EVENT") is not None):
            out.append(p)
    return out


EVENT_FILES = _files_with_events()


@requires_corpus
def test_corpus_has_event_files() -> None:
    assert len(EVENT_FILES) >= 30       # 2.2 / 8.5: header events in 20, EVENT in 19 files


@requires_corpus
@pytest.mark.parametrize("path", EVENT_FILES, ids=[corpus_id(p) for p in EVENT_FILES])
def test_corpus_events_match_parameters_and_header(path) -> None:
    data = path.read_bytes()
    exp = expected_for(path)
    hdr, hdr_rate = _header_events(data)
    point = _group(exp, "POINT") if exp else None
    rate = _f(point["RATE"]["value"][0]) if point and "RATE" in point else hdr_rate
    trial = _group(exp, "TRIAL") if exp else None
    if trial and "ACTUAL_START_FIELD" in trial:
        w = [v % 65536 for v in trial["ACTUAL_START_FIELD"]["value"]]
        first = w[0] + 65536 * w[1]
    else:
        big = data[0] >= 2 and data[(data[0] - 1) * 512 + 3] == 86
        first = struct.unpack(">H" if big else "<H", data[6:8])[0]
    with c3dlazy.open(path, mode="lenient") as f:
        events = list(f.events)
    got_hdr = [e for e in events if e.source == "header"]
    got_par = [e for e in events if e.source == "parameters"]
    # header: times from the first stored frame (2.2)
    assert [(e.label, e.display) for e in got_hdr] == [(lab, d) for lab, _, d in hdr]
    for e, (_, t, _) in zip(got_hdr, hdr, strict=True):
        assert e.time == pytest.approx(t, rel=1e-6, abs=1e-9)
        assert e.frame == round(t * rate)
    # parameters: clip to USED and to the shortest array; Vicon times from capture frame 1
    ev = _group(exp, "EVENT") if exp else None
    if ev is None:
        assert got_par == []
        return
    times = [_f(v) for v in ev["TIMES"]["value"]] if "TIMES" in ev else []
    if "TIMES" in ev and len(ev["TIMES"]["dimensions"]) == 2:
        times = [60 * times[2 * i] + times[2 * i + 1] for i in range(len(times) // 2)]
    n = int(ev["USED"]["value"][0]) if "USED" in ev else len(times)
    n = min(n, len(times))
    assert len(got_par) == n
    icons = ev.get("ICON_IDS") or ev.get("ICONS_IDS")
    for i, e in enumerate(got_par):
        t = times[i]
        assert e.time == pytest.approx(t, rel=1e-5, abs=1e-6)   # JSON: 6 significant digits
        # frame = round(t * rate) + 1 - first, within the JSON rounding of t
        assert abs(e.frame - 1 + first - t * rate) <= 0.5 + 1e-5 * abs(t * rate)
        for key, attr in (("LABELS", "label"), ("CONTEXTS", "context"),
                          ("DESCRIPTIONS", "description"), ("SUBJECTS", "subject")):
            if key in ev:
                assert getattr(e, attr) == ev[key]["value"][i].rstrip(" "), (key, i)
        if icons is not None:
            assert e.icon_id == icons["value"][i]
        if "GENERIC_FLAGS" in ev:
            assert e.generic_flag == ev["GENERIC_FLAGS"]["value"][i] % 256


def test_gait_pig_nz_times_map_to_stored_frames() -> None:
    """6.4: first frame 300 at 120 Hz; times 3.13-4.72 s lie beyond the 2.5 s stored."""
    with c3dlazy.open(corpus_path("c3d.org/sample_03/gait-pig-nz.c3d")) as f:
        assert (f.first_frame, f.point_rate, f.frame_count) == (300, 120.0, 301)
        ev = list(f.events)
    assert len(ev) == 7 and all(e.source == "parameters" for e in ev)
    # round(3.13333 * 120) = 376 is capture frame 377, the stored index 377 - 300 = 77
    assert (ev[0].context, ev[0].label, ev[0].frame) == ("Right", "Foot Strike", 77)
    # 4.72083 s * 120 = 566.5 -> 567 (capture frame 567 + 1) -> index 267
    assert ev[5].frame == round(4.7208333 * 120) + 1 - 300 == 267
    assert all(0 <= e.frame < 301 for e in ev)
    assert max(e.time for e in ev) > 301 / 120        # beyond the stored duration: Vicon


def test_events_dataframe() -> None:
    pytest.importorskip("pandas")
    with c3dlazy.open(corpus_path("c3d.org/sample_03/gait-pig-nz.c3d")) as f:
        df = f.events_dataframe()
        assert list(df["frame"]) == [e.frame for e in f.events]
        assert list(df["context"])[:3] == ["Right"] * 3
        assert set(df["source"]) == {"parameters"}


# --------------------------------------------------------------------------- malformed files

def _point_group() -> list[bytes]:
    return [group_record("POINT", 1), int_param("USED", 1, 0), int_param("FRAMES", 1, 0),
            real_param("SCALE", 1, -1.0), real_param("RATE", 1, 100.0),
            int_param("DATA_START", 1, 3)]


def _event_file(*, used: int, times: list[float], labels: list[str], contexts=None,
                icon_key: str = "ICON_IDS", icons=None, times_1d: bool = False,
                header_events=()) -> bytes:
    rec = [*_point_group(), group_record("EVENT", 2), int_param("USED", 2, used)]
    if times_1d:
        rec.append(param_record("TIMES", 2, 4, (len(times),),
                                b"".join(enc_real(t) for t in times)))
    else:
        flat = [v for t in times for v in (0.0, t)]
        rec.append(param_record("TIMES", 2, 4, (2, len(times)),
                                b"".join(enc_real(v) for v in flat)))
    rec.append(param_record("LABELS", 2, -1, (16, len(labels)), char_data(labels, 16)))
    if contexts is not None:
        rec.append(param_record("CONTEXTS", 2, -1, (8, len(contexts)), char_data(contexts, 8)))
    if icons is not None:
        rec.append(param_record(icon_key, 2, 2, (len(icons),),
                                b"".join(enc_i16(v) for v in icons)))
    return build_c3d(rec, rate=100.0, events=list(header_events))


def _codes(f) -> list[str]:
    return [d.code for d in f.diagnostics]


def test_well_formed_events_in_both_modes() -> None:
    data = _event_file(used=2, times=[0.5, 1.25], labels=["Foot Strike", "Foot Off"],
                       contexts=["Left", "Right"], icons=[1, 2],
                       header_events=[("RHS", 0.25, 1)])
    for mode in ("strict", "lenient"):
        with c3dlazy.open(data, mode=mode) as f:
            ev = list(f.events)
        assert [(e.source, e.label, e.context, e.frame, e.icon_id) for e in ev] == [
            ("header", "RHS", "", 25, None),
            ("parameters", "Foot Strike", "Left", 50, 1),
            ("parameters", "Foot Off", "Right", 125, 2)]


def _warned(f, code: str) -> list:
    """The ``code`` diagnostics of ``f``; 9.2 rows 32/33 are WARN in both modes."""
    found = [d for d in f.diagnostics if d.code == code]
    assert found, f"{code} not reported: {_codes(f)}"
    assert all(d.severity is c3dlazy.Severity.WARN for d in found), found
    return found


def test_unequal_arrays_clip_to_shortest_with_a_warning_in_both_modes() -> None:
    # C3D-FORMAT.md 9.2 row 32: strict warns, lenient clips to the shortest -- both clip
    data = _event_file(used=3, times=[0.5, 1.0, 1.5], labels=["A", "B"])
    for mode in ("strict", "lenient"):
        with c3dlazy.open(data, mode=mode) as f:
            ev = list(f.events)
            assert [(e.label, e.time, e.frame) for e in ev] == [("A", 0.5, 50), ("B", 1.0, 100)]
            (d,) = _warned(f, "EVENT_ARRAYS_MISMATCH")
            assert (d.raw, d.chosen) == (3, 2)


def test_non_finite_times_reported() -> None:
    data = _event_file(used=2, times=[math.nan, 1.0], labels=["A", "B"])
    for mode in ("strict", "lenient"):
        with c3dlazy.open(data, mode=mode) as f:
            ev = list(f.events)
            assert [e.label for e in ev] == ["A", "B"]
            assert math.isnan(ev[0].time) and ev[0].frame is None and ev[1].frame == 100
            (d,) = _warned(f, "EVENT_TIME_INVALID")
            assert d.where == "EVENT:TIMES" and math.isnan(d.raw)


def test_non_finite_header_time_reported() -> None:
    data = bytearray(_event_file(used=0, times=[], labels=[], header_events=[("RHS", 1.0, 1)]))
    data[304:308] = struct.pack("<f", math.inf)
    for mode in ("strict", "lenient"):
        with c3dlazy.open(bytes(data), mode=mode) as f:
            (e,) = f.events
            assert e.label == "RHS" and math.isnan(e.time) and e.frame is None
            (d,) = _warned(f, "EVENT_TIME_INVALID")
            assert d.raw == math.inf


def test_one_dimensional_times_are_seconds() -> None:
    data = _event_file(used=2, times=[0.5, 61.0], labels=["A", "B"], times_1d=True)
    for mode in ("strict", "lenient"):
        with c3dlazy.open(data, mode=mode) as f:
            assert [e.frame for e in f.events] == [50, 6100]
            assert "EVENT_TIMES_1D" in _codes(f)


def test_icons_ids_misspelling_is_an_alias_in_lenient_mode_only() -> None:
    data = _event_file(used=1, times=[0.5], labels=["A"], icon_key="ICONS_IDS", icons=[7])
    with c3dlazy.open(data, mode="strict") as f:
        assert f.events[0].icon_id is None
        assert "NAME_ALIAS" in _codes(f)
    with c3dlazy.open(data, mode="lenient") as f:
        assert f.events[0].icon_id == 7
        assert "NAME_ALIAS" in _codes(f)


def test_used_beyond_arrays_from_a_hostile_count() -> None:
    # USED = -1 reads 65535 (7.2): clipped to the one entry that exists, never 65535 events
    data = _event_file(used=-1, times=[0.5], labels=["A"])
    for mode in ("strict", "lenient"):
        with c3dlazy.open(data, mode=mode) as f:
            assert [(e.label, e.frame) for e in f.events] == [("A", 50)]
            (d,) = _warned(f, "EVENT_ARRAYS_MISMATCH")
            assert (d.raw, d.chosen) == (65535, 1)


def test_event_as_dict_is_json_safe() -> None:
    import json
    data = _event_file(used=2, times=[math.nan, 1.0], labels=["A", "B"])
    with c3dlazy.open(data, mode="lenient") as f:
        text = json.dumps([e.as_dict() for e in f.events], allow_nan=False)
    assert json.loads(text)[0]["time"] is None
    assert np.isfinite(json.loads(text)[1]["time"])
