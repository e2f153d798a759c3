"""The fuzz promise covers the derived views of issue 13 (events, point types, markers, force
platforms, rotations): a file holding all of them and deterministic mutations of its
parameter section and rotation bytes end in data or a C3DError, in both modes."""

from __future__ import annotations

import random

import numpy as np
import pytest

import c3dlazy
from c3dlazy import ParamSpec
from c3dlazy.forceplates import ForcePlatform
from c3dlazy.rotations import Rotations
from fuzz import promise


def _all_views(tmp_path) -> bytes:
    rng = np.random.default_rng(3)
    frames, S = 30, 2
    an = rng.normal(0, 50, (frames * S, 8)).astype(np.float32)
    an[:, 2] += 300
    corners = [232, 254, 0, -232, 254, 0, -232, -254, 0, 232, -254, 0] * 2
    params = {
        "FORCE_PLATFORM": {
            "USED": ParamSpec(2, "int"), "TYPE": ParamSpec([2, 3], "int"),
            "ZERO": ParamSpec([1, 5], "int"),
            "CHANNEL": ParamSpec([1, 2, 3, 4, 5, 6, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8], "int",
                                 dims=(8, 2)),
            "CORNERS": ParamSpec([float(c) for c in corners], "float", dims=(3, 4, 2)),
            "ORIGIN": ParamSpec([0.0, 0.0, -40.0, 120.0, 200.0, -50.0], "float", dims=(3, 2))},
        "EVENT": {"USED": ParamSpec(2, "int"), "TIMES": ParamSpec([0.0, 0.1, 0.0, 0.2], "float",
                                                                   dims=(2, 2)),
                  "LABELS": ["Foot Strike", "Foot Off"], "CONTEXTS": ["Left", "Right"]},
        "POINT": {"ANGLES": ["LKneeAngles"]},
    }
    m = rng.normal(size=(frames, 2, 4, 4))
    path = str(tmp_path / "views.c3d")
    c3dlazy.write(path, rng.normal(size=(frames, 3, 3)), analogs=an, point_rate=100.0,
                  analog_rate=200.0, parameters=params, rotations=m,
                  point_labels=["LASI", "RASI", "LKneeAngles"],
                  events=[("RHS", 0.05, True)])
    with open(path, "rb") as fh:
        return fh.read()


def test_views_are_read_by_the_promise(tmp_path, monkeypatch) -> None:
    data = _all_views(tmp_path)
    with c3dlazy.open(data) as f:
        assert len(f.events) == 3 and len(f.force_platforms) == 2
        assert f.rotations.shape == (30, 2, 4, 4) and f.point_types.angles == ["LKneeAngles"]
    calls = {"plates": 0, "rotations": 0}
    compute = ForcePlatform._compute
    getitem = Rotations.__getitem__

    def counting_compute(self, key, which):
        calls["plates"] += 1
        return compute(self, key, which)

    def counting_getitem(self, key):
        calls["rotations"] += 1
        return getitem(self, key)

    monkeypatch.setattr(ForcePlatform, "_compute", counting_compute)
    monkeypatch.setattr(Rotations, "__getitem__", counting_getitem)
    outcomes = promise.check(data, sources=("bytes",))
    assert all(not o.step_errors for o in outcomes), [o.step_errors for o in outcomes]
    assert calls["plates"] >= 2 * 5 * 2 and calls["rotations"] >= 2


@pytest.mark.parametrize("seed", range(6))
def test_mutated_views_keep_the_promise(tmp_path, seed: int) -> None:
    data = _all_views(tmp_path)
    with c3dlazy.open(data) as f:
        ps, pe = 512, f.layout.data_offset
        rs = (int(f["ROTATION:DATA_START"]) - 1) * 512
    rnd = random.Random(seed)
    for _ in range(12):
        b = bytearray(data)
        for _ in range(rnd.randint(1, 6)):
            lo, hi = (ps, pe) if rnd.random() < 0.8 else (rs, len(b))
            b[rnd.randrange(lo, hi)] = rnd.randrange(256)
        promise.check(bytes(b), sources=("bytes", "stream"))
