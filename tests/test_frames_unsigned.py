"""Issue 5: frame-count resolution for long captures and the unsigned-interpretation engine.

Files are hand-built with the independent builder in conftest.py (the corpus has no file over
32767 frames and no unsigned file), so these tests check the reader against the format rules
of C3D-FORMAT.md 6 and 7, not against our own writer.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import (
    BLOCK,
    build_c3d,
    char_data,
    corpus_path,
    enc_i16,
    enc_real,
    enc_u16,
    group_record,
    int_param,
    param_record,
    real_param,
)

import c3dlazy

FRAME_COUNTS = [32767, 32768, 40000, 65535, 65536, 70000, 140000]


def _float_frames(n: int, points: int = 1) -> np.ndarray:
    """Float frames whose point 0 encodes the frame index: (i, i % 977, -i), W4 = 0."""
    i = np.arange(n, dtype=np.float32)
    fr = np.zeros((n, points, 4), dtype="<f4")
    fr[:, 0, 0] = i
    fr[:, 0, 1] = i % 977
    fr[:, 0, 2] = -i
    return fr


def _long_file(n: int, encoding: str) -> bytes:
    """One float point, ``n`` frames, frame count written the way ``encoding`` says."""
    recs = [group_record("POINT", 1, "points")]
    recs.append(int_param("USED", 1, 1))
    recs.append(real_param("SCALE", 1, -1.0))
    recs.append(real_param("RATE", 1, 100.0))
    header_last = min(n, 65535)
    if encoding == "int16":                       # (a) uint16 pattern, negative when signed
        recs.append(param_record("FRAMES", 1, 2, (), enc_u16(n)))
    elif encoding == "real":                      # (b)
        recs.append(real_param("FRAMES", 1, float(n)))
    elif encoding == "long_frames":               # (c) saturated int + LONG_FRAMES
        recs.append(param_record("FRAMES", 1, 2, (), enc_u16(min(n, 65535))))
        recs.append(real_param("LONG_FRAMES", 1, float(n)))
    elif encoding == "trial":                     # (d) TRIAL words, high word for n > 65535
        recs.append(param_record("FRAMES", 1, 2, (), enc_u16(min(n, 65535))))
        recs.append(group_record("TRIAL", 2, ""))
        recs.append(param_record("ACTUAL_START_FIELD", 2, 2, (2,), enc_u16(1) + enc_u16(0)))
        recs.append(param_record("ACTUAL_END_FIELD", 2, 2, (2,),
                                 enc_u16(n % 65536) + enc_u16(n // 65536)))
    elif encoding == "minus_one":                 # (e) ezc3d: FRAMES = -1, header last 65535
        recs.append(int_param("FRAMES", 1, -1))
        header_last = 65535
    else:
        raise AssertionError(encoding)
    data = _float_frames(n).tobytes()
    return build_c3d(recs, data=data, points=1, first=1, last=header_last, scale=-1.0,
                     rate=100.0)


def _cases():
    for n in FRAME_COUNTS:
        if n <= 65535:
            yield n, "int16"
        yield n, "real"
        if n >= 65535:
            yield n, "long_frames"
            yield n, "minus_one"
        yield n, "trial"


@pytest.mark.parametrize("n,encoding", list(_cases()), ids=lambda v: str(v))
def test_long_capture_frame_count_and_data(n: int, encoding: str) -> None:
    raw = _long_file(n, encoding)
    for mode in ("strict", "lenient"):
        with c3dlazy.open(raw, mode=mode) as f:
            assert f.frame_count == n, (mode, dict(f.interpretation))
            for i in (0, n // 2, n - 1):
                assert f.points[i, 0].tolist() == [float(i), float(i % 977), float(-i)]
            assert f.points.shape == (n, 1, 3)
            interp = f.interpretation
            assert interp["frame_count"] == n
            assert interp["frame_count_source"] is not None
            assert "frame_count_candidates" in interp
            if encoding in ("int16",) and n > 32767:
                # the count is negative when read signed: a certain unsigned indicator (7.2)
                assert f.unsigned.is_unsigned
                assert any(e.field == "POINT:FRAMES" and e.signed < 0 and e.chosen == n
                           for e in f.unsigned.evidence)
            if encoding == "trial" and n > 65535:
                assert interp["frame_count_source"] == "trial"
            if encoding == "long_frames":
                assert interp["frame_count_source"] == "long"


def test_frames_minus_one_reports_saturation() -> None:
    with c3dlazy.open(_long_file(70000, "minus_one"), mode="lenient") as f:
        assert f.frame_count == 70000
        assert "FRAMES_SATURATED" in [d.code for d in f.diagnostics]
        assert f.interpretation["frame_count_source"].startswith("file size")


def test_trial_high_word_nonzero_is_combined_with_65536() -> None:
    with c3dlazy.open(_long_file(140000, "trial")) as f:
        cands = f.interpretation["frame_count_candidates"]
        assert cands["trial"] == 140000
        assert cands["header"] == 65535
        assert "FRAMES_CONFLICT" in [d.code for d in f.diagnostics]


def test_trial_multiplier_65535_fallback() -> None:
    # a writer that copied the guide's 65535 multiplier: end = 70000 stored as (70000-65535, 1)
    n = 70000
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, -1.0),
            real_param("RATE", 1, 100.0), group_record("TRIAL", 2),
            param_record("ACTUAL_START_FIELD", 2, 2, (2,), enc_u16(1) + enc_u16(0)),
            param_record("ACTUAL_END_FIELD", 2, 2, (2,), enc_u16(n - 65535) + enc_u16(1))]
    raw = build_c3d(recs, data=_float_frames(n).tobytes(), points=1, last=65535, scale=-1.0)
    with c3dlazy.open(raw, mode="lenient") as f:
        assert f.frame_count == n
        assert "TRIAL_MULTIPLIER_65535" in [d.code for d in f.diagnostics]


def test_trial_two_dimensional_storage() -> None:
    # TRIAL words stored as dims (2, 1) (seen in real files): still two words
    n = 1000
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, -1.0),
            group_record("TRIAL", 2),
            param_record("ACTUAL_START_FIELD", 2, 2, (2, 1), enc_u16(5) + enc_u16(0)),
            param_record("ACTUAL_END_FIELD", 2, 2, (2, 1), enc_u16(5 + n - 1) + enc_u16(0))]
    raw = build_c3d(recs, data=_float_frames(n).tobytes(), points=1, first=5, last=5 + n - 1)
    with c3dlazy.open(raw) as f:
        assert f.frame_count == n
        assert f.first_frame == 5


@pytest.mark.parametrize("claim", ["real", "trial", "header"])
def test_claimed_4e9_frames_in_1kb(claim: str) -> None:
    """A file that claims ~4e9 frames but holds 1 KB of data: never the claimed number."""
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, -1.0)]
    if claim == "real":
        recs.append(real_param("FRAMES", 1, 4.0e9))
    elif claim == "trial":
        recs += [group_record("TRIAL", 2),
                 param_record("ACTUAL_START_FIELD", 2, 2, (2,), enc_u16(1) + enc_u16(0)),
                 param_record("ACTUAL_END_FIELD", 2, 2, (2,), enc_u16(0xFFFF) + enc_u16(0xFFFF))]
    data = _float_frames(64).tobytes()          # 64 frames x 16 bytes = 1 KB
    raw = build_c3d(recs, data=data, points=1, last=65535 if claim == "header" else 64)
    with c3dlazy.open(raw, mode="lenient") as f:
        if claim == "header":
            # header 1..65535 with nothing else: 64 fit; reported
            assert f.frame_count == 64
        else:
            assert f.frame_count == 64
        assert np.asarray(f.points).shape == (64, 1, 3)
        assert "FRAMES_EXCEEDS_FILE" in [d.code for d in f.diagnostics]
    if claim == "header":
        with pytest.raises(c3dlazy.TruncatedError):
            c3dlazy.open(raw, mode="strict")
    else:
        # the other candidates (header 1..64) fit: strict mode can resolve it by the size
        with c3dlazy.open(raw, mode="strict") as f:
            assert f.frame_count == 64


def test_claimed_4e9_frames_without_fitting_candidate() -> None:
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, -1.0),
            real_param("FRAMES", 1, 4.0e9)]
    raw = build_c3d(recs, data=_float_frames(64).tobytes(), points=1, last=0, first=0)
    with pytest.raises(c3dlazy.TruncatedError):
        c3dlazy.open(raw, mode="strict")
    with c3dlazy.open(raw, mode="lenient") as f:
        assert f.frame_count == 64
        assert "TRUNCATED" in [d.code for d in f.diagnostics]


def test_point_used_above_32767() -> None:
    P, n = 40000, 2
    fr = np.zeros((n, P, 4), dtype="<f4")
    fr[:, :, 0] = np.arange(P, dtype=np.float32)
    fr[1, :, 1] = 7.0
    recs = [group_record("POINT", 1), param_record("USED", 1, 2, (), enc_u16(P)),
            real_param("SCALE", 1, -1.0), int_param("FRAMES", 1, n)]
    raw = build_c3d(recs, data=fr.tobytes(), points=P, last=n, scale=-1.0)
    with c3dlazy.open(raw) as f:
        assert f.point_count == P
        assert f.points[1, P - 1].tolist() == [float(P - 1), 7.0, 0.0]
        assert any(e.field == "POINT:USED" and e.chosen == P for e in f.unsigned.evidence)
        assert f.unsigned.is_unsigned


def test_analog_used_above_32767() -> None:
    A, n = 33000, 3
    analog = (np.arange(n * A, dtype=np.int64) % 1000).astype("<i2").reshape(n, A)
    fr = analog.tobytes()
    recs = [group_record("POINT", 1), int_param("USED", 1, 0), real_param("SCALE", 1, 1.0),
            int_param("FRAMES", 1, n), group_record("ANALOG", 2),
            param_record("USED", 2, 2, (), enc_u16(A)), real_param("RATE", 2, 50.0)]
    # header word 3 (A x S = 33000) fits in 16 bits unsigned
    raw = build_c3d(recs, data=fr, points=0, analog=A, samples=1, last=n, scale=1.0)
    with c3dlazy.open(raw) as f:
        assert f.analog_channel_count == A
        np.testing.assert_array_equal(np.asarray(f.raw_analogs), analog)
        assert any(e.field == "ANALOG:USED" and e.chosen == A for e in f.unsigned.evidence)


def test_data_start_above_32767_blocks(tmp_path) -> None:
    ds = 40000                                   # block 40000 = byte offset ~20 MB (sparse)
    n = 10
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, -1.0),
            param_record("DATA_START", 1, 2, (), enc_u16(ds)), int_param("FRAMES", 1, n)]
    head = build_c3d(recs, points=1, last=n, data_start=ds)
    path = tmp_path / "sparse.c3d"
    with open(path, "wb") as fh:
        fh.write(head)
        fh.seek((ds - 1) * BLOCK)
        fh.write(_float_frames(n).tobytes())
    with c3dlazy.open(path) as f:
        assert f.layout.data_start_block == ds
        assert f.frame_count == n
        assert f.points[n - 1, 0].tolist() == [n - 1.0, float((n - 1) % 977), -(n - 1.0)]
        assert any(e.field == "POINT:DATA_START" and e.chosen == ds for e in f.unsigned.evidence)


def _unsigned_analog_file(with_format: bool) -> tuple[bytes, np.ndarray]:
    """Integer file, 2 channels of offset-binary uint16 codes around 32768 (offset 32768)."""
    n = 200
    t = np.arange(n)
    codes = np.stack([32768 + (3000 * np.sin(t / 7)).astype(np.int64),
                      32768 + (2000 * np.cos(t / 5)).astype(np.int64)], axis=1)
    frames = np.zeros((n, 4 + 2), dtype="<u2")
    frames[:, 0:3] = 10                          # one valid point, x = y = z = 10 units
    frames[:, 4:6] = codes
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, 0.5),
            int_param("FRAMES", 1, n), group_record("ANALOG", 2), int_param("USED", 2, 2),
            real_param("RATE", 2, 50.0),
            param_record("OFFSET", 2, 2, (2,), enc_u16(32768) * 2),
            param_record("SCALE", 2, 4, (2,), enc_real(0.01) * 2),
            real_param("GEN_SCALE", 2, 1.0)]
    if with_format:
        recs.append(param_record("FORMAT", 2, -1, (8,), char_data(["UNSIGNED"], 8)))
    raw = build_c3d(recs, data=frames.tobytes(), points=1, analog=2, samples=1, last=n,
                    scale=0.5)
    expected = (codes.astype(np.float64) - 32768) * 0.01
    return raw, expected


@pytest.mark.parametrize("mode", ["strict", "lenient"])
def test_unsigned_analog_with_format(mode: str) -> None:
    raw, expected = _unsigned_analog_file(with_format=True)
    with c3dlazy.open(raw, mode=mode) as f:
        np.testing.assert_allclose(np.asarray(f.analogs), expected, rtol=1e-6, atol=1e-6)
        assert f.raw_analogs.dtype == np.uint16
        assert f.interpretation["analog_format"] == "unsigned"


def test_unsigned_analog_without_format_lenient_detects() -> None:
    raw, expected = _unsigned_analog_file(with_format=False)
    with c3dlazy.open(raw, mode="lenient") as f:
        np.testing.assert_allclose(np.asarray(f.analogs), expected, rtol=1e-6, atol=1e-6)
        codes = [d.code for d in f.diagnostics]
        assert "UNSIGNED_ANALOG_HEURISTIC" in codes
        assert any(e.rule.startswith("analog") for e in f.unsigned.evidence)
        # analog heuristics are evidence about samples, not a count/index rule
        assert not f.unsigned.is_unsigned


def test_unsigned_analog_without_format_strict_reports_only() -> None:
    raw, expected = _unsigned_analog_file(with_format=False)
    with c3dlazy.open(raw, mode="strict") as f:
        got = np.asarray(f.analogs)
        # strict mode follows ANALOG:FORMAT (absent = signed): the offset -32768 and the
        # signed samples are used as stored, so the values differ from the unsigned reading
        assert not np.allclose(got, expected)
        assert "UNSIGNED_ANALOG_HEURISTIC" in [d.code for d in f.diagnostics]
        assert any("strict" in e.rule for e in f.unsigned.evidence)


def test_unsigned_override() -> None:
    raw, expected = _unsigned_analog_file(with_format=False)
    with c3dlazy.open(raw, mode="strict", unsigned=True) as f:
        np.testing.assert_allclose(np.asarray(f.analogs), expected, rtol=1e-6, atol=1e-6)
        assert f.unsigned.is_unsigned
    with c3dlazy.open(_long_file(40000, "int16"), unsigned=False, mode="lenient") as f:
        # told the file is signed: POINT:FRAMES = -25536 is no count; the header range decides
        assert f.frame_count == 40000
        assert f.interpretation["frame_count_source"] == "header"
        assert not f.unsigned.is_unsigned


def test_16bitanalog_unsigned_offsets_without_format() -> None:
    """c3d.org/sample_07/16bitanalog.c3d: no ANALOG:FORMAT, offsets 32767 and -32768 (= 32768)."""
    path = corpus_path("c3d.org/sample_07/16bitanalog.c3d")
    with c3dlazy.open(path, mode="lenient") as f:
        off = f.parameters["ANALOG:OFFSET"].value
        neg = np.nonzero(np.asarray(off)[:f.analog_channel_count] < 0)[0]
        assert neg.size == 7
        cal = f.calibration
        np.testing.assert_array_equal(cal.offset[neg], 32768.0)
        raw = np.asarray(f.raw_analogs, dtype=np.float64)
        # with the unsigned offset the calibrated signal is centred near zero
        med = np.median(raw[:, neg], axis=0)
        assert np.all(np.abs(med - 32768) < 200)
        fields = {e.field for e in f.unsigned.evidence}
        assert {f"ANALOG:OFFSET[{c}]" for c in neg} <= fields
    with c3dlazy.open(path, mode="strict") as f:
        assert np.all(f.calibration.offset[neg] == -32768.0)
        assert "UNSIGNED_ANALOG_HEURISTIC" in [d.code for d in f.diagnostics]


def test_unsigned_value_for_index_fields() -> None:
    # FORCE_PLATFORM:CHANNEL holds channel indices: 40000 stored as int16 reads -25536
    recs = [group_record("POINT", 1), int_param("USED", 1, 0), real_param("SCALE", 1, -1.0),
            group_record("FORCE_PLATFORM", 3),
            param_record("CHANNEL", 3, 2, (2,), enc_u16(40000) + enc_i16(7)),
            param_record("OTHER", 3, 2, (1,), enc_i16(-5))]
    with c3dlazy.open(build_c3d(recs, last=0)) as f:
        assert f["FORCE_PLATFORM:CHANNEL"].tolist() == [-25536, 7]      # as stored (signed)
        assert f.unsigned_value("FORCE_PLATFORM:CHANNEL").tolist() == [40000, 7]
        assert f.unsigned_value("FORCE_PLATFORM:OTHER").tolist() == [-5]  # not an index field
        assert any(e.field.startswith("FORCE_PLATFORM:CHANNEL") for e in f.unsigned.evidence)


def test_continuation_lists_merge_beyond_255() -> None:
    # 300 channels: LABELS holds 255, LABELS2 the rest; UNITS / DESCRIPTIONS likewise (8.1, 8.2)
    A = 300
    names = [f"C{i:03d}" for i in range(A)]
    recs = [group_record("POINT", 1), int_param("USED", 1, 0), real_param("SCALE", 1, -1.0),
            group_record("ANALOG", 2), int_param("USED", 2, A), real_param("RATE", 2, 100.0)]
    for base, values, width in (("LABELS", names, 4), ("UNITS", ["V"] * 255 + ["mV"] * 45, 2),
                                ("DESCRIPTIONS", [n.lower() for n in names], 4)):
        first, rest = values[:255], values[255:]
        recs.append(param_record(base, 2, -1, (width, len(first)), char_data(first, width)))
        recs.append(param_record(base + "2", 2, -1, (width, len(rest)), char_data(rest, width)))
    recs.append(param_record("SCALE", 2, 4, (255,), enc_real(2.0) * 255))
    recs.append(param_record("SCALE2", 2, 4, (45,), enc_real(3.0) * 45))
    recs.append(param_record("OFFSET", 2, 2, (255,), enc_i16(1) * 255))
    recs.append(param_record("OFFSET2", 2, 2, (45,), enc_i16(-4) * 45))
    data = np.full((2, A), 10, dtype="<f4").tobytes()
    raw = build_c3d(recs, data=data, analog=A, samples=1, last=2, scale=-1.0, rate=100.0)
    with c3dlazy.open(raw) as f:
        assert f.analog_labels == names
        assert f.analog_units[254:256] == ["V", "mV"] and len(f.analog_units) == A
        assert f.analog_descriptions[299] == "c299"
        got = np.asarray(f.analogs)
        np.testing.assert_array_equal(got[:, :255], (10 - 1) * 2.0)
        np.testing.assert_array_equal(got[:, 255:], (10 + 4) * 3.0)


def test_saturated_count_on_a_stream_reads_to_the_end() -> None:
    """POINT:FRAMES = -1, header 1..65535, size unknown (a pipe): frames until the stream ends."""
    import io

    class Pipe(io.RawIOBase):          # non-seekable, like a socket or an upload body
        def __init__(self, data: bytes) -> None:
            self._b = io.BytesIO(data)

        def readable(self) -> bool:
            return True

        def readinto(self, buf) -> int:
            return self._b.readinto(buf)

    n = 70000
    raw = _long_file(n, "minus_one")
    with c3dlazy.open(Pipe(raw), mode="strict") as f:
        assert f.layout.open_ended
        got = 0
        last = None
        for ch in f.iter_chunks(frames=8192):
            assert ch.start == got
            got = ch.stop
            last = ch.points[-1, 0].tolist()
        assert got == n and f.frame_count == n
        assert last == [n - 1.0, float((n - 1) % 977), -(n - 1.0)]
        assert "FRAMES_FROM_STREAM" in [d.code for d in f.diagnostics]


def test_trial_start_missing_never_borrows_the_end_field() -> None:
    # lenient six-character fallback must not read ACTUAL_END_FIELD as ACTUAL_START_FIELD
    n = 100
    recs = [group_record("POINT", 1), int_param("USED", 1, 1), real_param("SCALE", 1, -1.0),
            int_param("FRAMES", 1, n), group_record("TRIAL", 2),
            param_record("ACTUAL_END_FIELD", 2, 2, (2,), enc_u16(n) + enc_u16(0))]
    raw = build_c3d(recs, data=_float_frames(n).tobytes(), points=1, last=n)
    with c3dlazy.open(raw, mode="lenient") as f:
        assert f.frame_count == n
        assert "trial" not in f.interpretation["frame_count_candidates"]
        # a user asking for it still gets the (reported) six-character fallback of 3.10
        assert f.parameters["TRIAL:ACTUAL_START_FIELD"].name == "ACTUAL_END_FIELD"


def test_analog_times_without_channels() -> None:
    with c3dlazy.open(_long_file(10, "real")) as f:
        assert f.analog_channel_count == 0
        assert np.asarray(f.analog_times).shape == (0,)     # no channels: no samples, no error
