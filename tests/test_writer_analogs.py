"""The writer takes physical analog values (issue 9 item 5): per-channel SCALE/OFFSET chosen so
each channel uses the 16-bit range, overrides, stored codes written as they are, non-finite
values refused by name. Expected values come from the C3D rule
``value = (raw - OFFSET) * SCALE * GEN_SCALE`` and from the promise, never from the writer."""

from __future__ import annotations

import io

import numpy as np
import pytest

import c3dlazy
from c3dlazy.writer import Writer, copy, write

F, S = 40, 10


def _read(data: bytes):
    f = c3dlazy.open(data, mode="strict")
    bad = [d for d in f.diagnostics if d.severity != c3dlazy.Severity.INFO]
    assert not bad, bad
    return f


def _write(an, storage="int", **kw) -> bytes:
    buf = io.BytesIO()
    pts = np.zeros((an.shape[0] // S, 1, 3))
    write(buf, pts, analogs=an, point_rate=100.0, analog_rate=100.0 * S, storage=storage,
          scale=0.05 if storage == "int" else None, **kw)
    return buf.getvalue()


def _span(an: np.ndarray) -> np.ndarray:
    return np.maximum(an.max(axis=0), 0) - np.minimum(an.min(axis=0), 0)


def test_emg_volts_keep_their_resolution():
    """The issue's example: volts (sigma 1) with integer storage came back rounded (error 0.5)."""
    rng = np.random.default_rng(1)
    emg = rng.normal(0, 1, (F * S, 3))
    with _read(_write(emg)) as f:
        got = np.asarray(f.analogs[:], dtype=np.float64)
        raw = np.asarray(f.raw_analogs[:], dtype=np.int64)
    err = np.abs(got - emg).max(axis=0)
    assert np.all(err <= _span(emg) / 65535), err          # within one step of range / 65535
    assert err.max() < 1e-3                                  # the bug lost 0.5
    assert np.all(raw.max(axis=0) - raw.min(axis=0) >= 65000)   # the 16-bit range is used


def test_one_sided_constant_and_zero_channels():
    rng = np.random.default_rng(2)
    an = np.stack([rng.uniform(0, 5, F * S),            # positive only
                   -rng.uniform(0, 5, F * S),           # negative only
                   np.full(F * S, 3.75),                # constant
                   np.full(F * S, -1e-3),               # small negative constant
                   np.zeros(F * S),                     # all zero
                   1000 + rng.normal(0, 1, F * S)], axis=1)   # a DC level
    with _read(_write(an)) as f:
        got = np.asarray(f.analogs[:], dtype=np.float64)
        scale = f.parameter_index.numbers("ANALOG:SCALE")
        offset = f.parameter_index.numbers("ANALOG:OFFSET")
    err = np.abs(got - an).max(axis=0)
    f32 = np.abs(an).max(axis=0) * 2.0 ** -22                # float32 result rounding
    assert np.all(err[:5] <= _span(an)[:5] / 65535 + f32[:5]), err
    assert err[4] == 0 and scale[4] != 0
    # the DC level: an integer OFFSET cannot move 65535 codes to 1000 +- 3, so the step is
    # limited by the level (documented in c3dlazy.analog_encoding): 1000 / 65534
    assert err[5] <= np.abs(an[:, 5]).max() / 131068 + f32[5]
    assert np.all(offset >= 0)                               # ezc3d applies abs(OFFSET)
    with _read(_write(an)) as f:                             # one-sided channels: full range
        raw = np.asarray(f.raw_analogs[:], dtype=np.int64)
    assert np.all(raw.max(axis=0)[:2] - raw.min(axis=0)[:2] >= 65000)


def test_overrides_are_written_and_applied():
    rng = np.random.default_rng(3)
    an = rng.normal(0, 2, (F * S, 2))
    scale = np.array([0.001, 0.0005], np.float32)
    offset = np.array([10, 2000])
    with _read(_write(an, analog_scale=scale, analog_offset=offset, gen_scale=0.5)) as f:
        assert np.array_equal(f.parameter_index.numbers("ANALOG:SCALE"), scale)
        assert np.array_equal(f.parameter_index.numbers("ANALOG:OFFSET"), offset)
        assert float(f["ANALOG:GEN_SCALE"]) == 0.5
        raw = np.asarray(f.raw_analogs[:], dtype=np.float64)
        got = np.asarray(f.analogs[:], dtype=np.float64)
    factor = scale.astype(np.float64) * 0.5
    assert np.array_equal(raw, np.round(an / factor + offset))
    np.testing.assert_allclose(got, (raw - offset) * factor, rtol=1e-6)
    # gen_scale alone: the per-channel scales are still chosen, and the values round-trip
    with _read(_write(an, gen_scale=-2.0)) as f:
        assert float(f["ANALOG:GEN_SCALE"]) == -2.0
        err = np.abs(np.asarray(f.analogs[:], dtype=np.float64) - an).max(axis=0)
    assert np.all(err <= _span(an) / 65535), err
    # an offset alone: the scale is chosen so the channel fits what that offset leaves
    with _read(_write(an, analog_offset=[0, -100])) as f:
        assert f.parameter_index.numbers("ANALOG:OFFSET").tolist() == [0, -100]
        err = np.abs(np.asarray(f.analogs[:], dtype=np.float64) - an).max(axis=0)
    assert np.all(err <= _span(an) / 65535 * 1.01), err


def test_raw_analogs_are_written_as_they_are_and_copy_keeps_them():
    codes = np.arange(F * S * 2, dtype=np.float64).reshape(F * S, 2) - 400
    data = _write(codes, raw_analogs=True, analog_scale=[0.5, 2.0], analog_offset=[1, -3])
    with _read(data) as f:
        assert np.array_equal(np.asarray(f.raw_analogs[:]), codes)
        np.testing.assert_allclose(np.asarray(f.analogs[:]),
                                   (codes - [1, -3]) * [0.5, 2.0], rtol=1e-6)
    out = io.BytesIO()
    copy(data, out)
    with _read(out.getvalue()) as g:
        assert np.array_equal(np.asarray(g.raw_analogs[:]), codes)
    with pytest.raises(ValueError, match="raw analog channel 1 sample 3"):
        bad = codes.copy()
        bad[3, 1] = 0.5
        _write(bad, raw_analogs=True)


def test_float_storage_stores_physical_values():
    rng = np.random.default_rng(4)
    an = rng.normal(0, 1e-3, (F * S, 2)).astype(np.float32).astype(np.float64)
    with _read(_write(an, storage="float")) as f:
        assert f.parameter_index.numbers("ANALOG:SCALE").tolist() == [1.0, 1.0]
        assert f.parameter_index.numbers("ANALOG:OFFSET").tolist() == [0, 0]
        assert np.array_equal(np.asarray(f.raw_analogs[:], dtype=np.float64), an)
        assert np.array_equal(np.asarray(f.analogs[:], dtype=np.float64), an)
    with _read(_write(an, storage="float", analog_scale=1e-3)) as f:
        raw = np.asarray(f.raw_analogs[:], dtype=np.float64)
        np.testing.assert_allclose(raw, an / np.float64(np.float32(1e-3)), rtol=1e-6)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_with_integer_storage_names_channel_and_sample(value):
    an = np.zeros((F * S, 3))
    an[17, 2] = value
    with pytest.raises(ValueError, match="channel 2 sample 17"):
        _write(an)
    # the streaming writer counts samples across chunks
    out = io.BytesIO()
    with pytest.raises(ValueError, match="channel 1 sample 25"), \
            Writer(out, n_points=0, n_analog=2, analog_samples_per_frame=S, point_rate=100.0,
                   storage="int", scale=1.0, analog_scale=1e-3) as w:
            w.write_frames(None, analogs=np.zeros((2 * S, 2)))
            chunk = np.zeros((2 * S, 2))
            chunk[5, 1] = value
            w.write_frames(None, analogs=chunk)


def test_streaming_integer_analogs_need_a_scale():
    with pytest.raises(ValueError, match="analog_scale"):
        Writer(io.BytesIO(), n_points=1, n_analog=2, point_rate=100.0, storage="int", scale=1.0)
    out = io.BytesIO()
    with pytest.raises(ValueError, match=r"channel 0 sample 0.*outside -32768\.\.32767"), \
            Writer(out, n_points=0, n_analog=1, point_rate=100.0, storage="int", scale=1.0,
                   analog_scale=1e-3) as w:
            w.write_frames(None, analogs=np.array([[40.0]]))   # 40000 codes


def test_more_than_255_channels_continue_in_scale2_offset2():
    rng = np.random.default_rng(5)
    A = 300
    an = rng.normal(0, 1, (2 * S, A)) * np.linspace(0.01, 100, A) + np.linspace(-50, 50, A)
    with _read(_write(an)) as f:
        assert f.parameters["ANALOG:SCALE"].dims == (255,)
        assert f.parameters["ANALOG:SCALE2"].dims == (45,)
        assert f.parameters["ANALOG:OFFSET2"].dims == (45,)
        got = np.asarray(f.analogs[:], dtype=np.float64)
    err = np.abs(got - an).max(axis=0)
    assert np.all(err <= np.abs(an).max(axis=0) / 65534 + 1e-9), err.max()
    # the channels that straddle zero get one step of their range / 65535
    straddle = (an.min(axis=0) < 0) & (an.max(axis=0) > 0)
    assert straddle.sum() > 20
    assert np.all(err[straddle] <= _span(an)[straddle] / 65535 * (1 + 1e-4) +
                  np.abs(an).max(axis=0)[straddle] * 2.0 ** -22)


def test_unsigned_format_uses_0_to_65535():
    rng = np.random.default_rng(6)
    an = rng.uniform(-3, 10, (F * S, 2))
    with _read(_write(an, parameters={"ANALOG": {"FORMAT": "UNSIGNED"}})) as f:
        raw = np.asarray(f.raw_analogs[:], dtype=np.int64)
        assert raw.min() >= 0 and raw.max() <= 65535
        assert np.all(raw.max(axis=0) - raw.min(axis=0) >= 65000)
        err = np.abs(np.asarray(f.analogs[:], dtype=np.float64) - an).max(axis=0)
    assert np.all(err <= _span(an) / 65535 + 10 * 2.0 ** -22), err


def test_bad_override_arguments():
    an = np.zeros((F * S, 2))
    for kw, msg in (({"analog_scale": [1.0]}, "2 entries"), ({"analog_scale": 0.0}, "non-zero"),
                    ({"analog_offset": 0.5}, "integers"), ({"analog_offset": 40000}, "-32768"),
                    ({"gen_scale": float("nan")}, "gen_scale")):
        with pytest.raises(ValueError, match=msg):
            _write(an, **kw)
