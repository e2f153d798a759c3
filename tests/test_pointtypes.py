"""f.point_types and f.markers (C3D-FORMAT.md 8.1), issue 13.

Expected types come from the corpus expected/*.json (POINT:LABELS, ANGLES, ... as read by
ezc3d and py-c3d); laziness is checked with a file object that records every read.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from conftest import corpus_files, corpus_id, corpus_path, expected_for, requires_corpus

import c3dlazy


class RecordingFile(io.BytesIO):
    """A seekable file object that records (offset, size) of every read."""

    def __init__(self, data: bytes) -> None:
        super().__init__(data)
        self.reads: list[tuple[int, int]] = []

    def fileno(self) -> int:
        raise io.UnsupportedOperation("no descriptor: positioned reads go through read()")

    def read(self, n: int | None = -1) -> bytes:
        pos = self.tell()
        out = super().read(n)
        self.reads.append((pos, len(out)))
        return out


def _point_lists(exp: dict) -> dict[str, list[str]] | None:
    for g in exp["parameters"]["groups"]:
        if g["name"] == "POINT":
            return {p["name"]: [s.rstrip(" ") for s in p.get("value", [])] for p in g["parameters"]
                    if p["type"] == -1}
    return None


TYPED = []
for _p in corpus_files():
    _e = expected_for(_p)
    _lists = _point_lists(_e) if _e else None
    if _lists and any(k in _lists for k in ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS")):
        TYPED.append(_p)


@requires_corpus
def test_corpus_has_typed_files() -> None:
    assert len(TYPED) >= 5


@requires_corpus
@pytest.mark.parametrize("path", TYPED, ids=[corpus_id(p) for p in TYPED])
def test_corpus_point_types(path) -> None:
    lists = _point_lists(expected_for(path))
    kinds = {"ANGLES": "angle", "FORCES": "force", "MOMENTS": "moment", "POWERS": "power",
             "SCALARS": "scalar"}
    pairs = lists.get("TYPE_GROUPS", [])
    for i in range(0, len(pairs) - 1, 2):
        kinds.setdefault(pairs[i].upper(), pairs[i + 1].lower())
    with c3dlazy.open(path, mode="lenient") as f:
        labels = f.point_labels
        assert labels == lists["LABELS"][:len(labels)] or "LABELS2" in lists
        expected = []
        for lab in labels:
            kind = "marker"
            for param, k in kinds.items():
                if lab in lists.get(param, []):
                    kind = k
                    break
            expected.append(kind)
        assert list(f.point_types.types) == expected
        markers = [i for i, k in enumerate(expected) if k == "marker"]
        assert f.markers.shape == (f.frame_count, len(markers), 3)
        n = min(f.frame_count, 7)
        np.testing.assert_array_equal(f.markers[:n], f.points[:n][:, markers])


def test_gait_pig_nz_counts() -> None:
    with c3dlazy.open(corpus_path("c3d.org/sample_03/gait-pig-nz.c3d")) as f:
        t = f.point_types
        # POINT:ANGLES (30, 12), FORCES (30, 8), MOMENTS (30, 8), POWERS (30, 6) of 85 points
        assert (len(t.angles), len(t.forces), len(t.moments), len(t.powers)) == (12, 8, 8, 6)
        assert len(t.markers) == 85 - 34 and "LHipAngles" in t.angles
        assert t.scalars == []


def test_markers_read_only_the_frames_asked_for() -> None:
    path = corpus_path("c3d.org/sample_03/gait-pig-nz.c3d")
    data = path.read_bytes()
    rec = RecordingFile(data)
    with c3dlazy.open(rec) as f:
        fb, d0 = f.layout.frame_bytes, f.layout.data_offset
        ref = np.asarray(f.points[100:110])[:, f.point_types.indices("marker")]
        rec.reads.clear()
        got = f.markers[100:110]
        np.testing.assert_array_equal(got, ref)
        data_reads = [(o, n) for o, n in rec.reads if o >= d0]
        assert data_reads, "nothing read"
        for o, n in data_reads:
            assert d0 + 100 * fb <= o and o + n <= d0 + 110 * fb, (o, n)
        # other index forms
        np.testing.assert_array_equal(f.markers[105], ref[5])
        np.testing.assert_array_equal(f.markers[100:110, 3], ref[:, 3])
        np.testing.assert_array_equal(f.markers[[101, 100], :, 2], ref[[1, 0], :, 2])
        assert f.markers[..., 0].shape == (f.frame_count, ref.shape[1])
