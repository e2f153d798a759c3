"""Seed corpus for the fuzz targets: ``python -m fuzz.seeds [--out fuzz/work/seeds]``.

Seeds come from three places, all written under ``fuzz/work/`` (git-ignored):

* the small files of the sample corpus (``../shared/corpus`` or
  ``$C3DLAZY_CORPUS``), and the first blocks of the larger ones (header,
  parameters and a few frames: a truncated file is a good seed too);
* files generated with ``c3dlazy.write`` (every processor x storage, points
  only, analog only, both, zero frames, unsigned analog);
* hand-built files from :func:`raw_c3d` for shapes the writer never produces
  (no parameters, unknown processor, orphan parameters, offset 0, records
  without a description-length byte, many dimensions, huge claimed counts).

The ``params`` target gets the parameter sections of all of them, prefixed by
the selector byte of :func:`fuzz.promise.params_input`.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import os
import struct
from pathlib import Path

from fuzz.rawc3d import build_c3d, enc_real, enc_u16, group_record, param_record

REPO = Path(__file__).resolve().parent.parent
WORK = REPO / "fuzz" / "work"
CORPUS = Path(os.environ.get("C3DLAZY_CORPUS", REPO.parent / "shared" / "corpus"))
BLOCK = 512
MAX_SEED = 32 * 1024          # libFuzzer's -max_len is taken from the largest seed


# -- raw files from the shared independent builder (fuzz/rawc3d.py) --------------------------

def real(v: float, fmt: str = "intel") -> bytes:
    return enc_real(v, fmt)


def i16(v: int, fmt: str = "intel") -> bytes:
    """A 16-bit word; negative values as their two's-complement pattern."""
    return enc_u16(v & 0xFFFF, fmt)


def group(name: str, gid: int, desc: bytes = b"", fmt: str = "intel") -> bytes:
    return group_record(name, gid, desc, fmt=fmt)


def param(name: str, gid: int, typ: int, dims: tuple[int, ...], data: bytes,
          desc: bytes = b"", fmt: str = "intel", offset: int | None = None) -> bytes:
    return param_record(name, gid, typ, dims, data, desc, fmt=fmt, offset=offset)


def raw_c3d(records: bytes = b"", *, fmt: str = "intel", proc: int | None = None, pb: int = 2,
            points: int = 0, analog: int = 0, first: int = 1, last: int = 0,
            scale: float = -1.0, data_start: int | None = None, samples: int = 0,
            rate: float = 50.0, data: bytes = b"", block_count: int | None = None) -> bytes:
    """Header + parameter section (+ data) as bytes; every field may be hostile."""
    return build_c3d(records, fmt=fmt, proc=proc, pb=pb, block_count=block_count, data=data,
                     data_start=data_start, points=points, analog=analog, first=first,
                     last=last, scale=scale, samples=samples, rate=rate)


def point_params(P: int, frames: int, scale: float, rate: float, fmt: str = "intel",
                 frames_real: bool = False) -> bytes:
    labels = b"".join(f"M{i:03d}".encode() for i in range(P))
    return (group("POINT", 1, b"points", fmt)
            + param("USED", 1, 2, (), i16(P, fmt), fmt=fmt)
            + (param("FRAMES", 1, 4, (), real(frames, fmt), fmt=fmt) if frames_real
               else param("FRAMES", 1, 2, (), i16(frames, fmt), fmt=fmt))
            + param("SCALE", 1, 4, (), real(scale, fmt), fmt=fmt)
            + param("RATE", 1, 4, (), real(rate, fmt), fmt=fmt)
            + (param("LABELS", 1, -1, (4, P), labels, fmt=fmt) if P and P <= 255 else b""))


# -- generated seeds -----------------------------------------------------------------------

def generated() -> dict[str, bytes]:
    """Small valid files from ``c3dlazy.write`` (when it works) and hand-built odd ones."""
    import numpy as np
    out: dict[str, bytes] = {}
    rng = np.random.default_rng(6)
    try:
        import c3dlazy
        write = getattr(c3dlazy, "write", None)
        if write is None:
            from c3dlazy.writer import write
    except Exception:
        write = None
    if write is not None:
        for proc in ("intel", "dec", "mips"):
            for storage in ("int", "float"):
                for kind, P, A, S, F in (("both", 3, 2, 2, 5), ("points", 4, 0, 0, 6),
                                         ("analog", 0, 3, 4, 4), ("empty", 2, 1, 1, 0)):
                    pts = rng.normal(0, 300, (F, P, 3)).astype(np.float32) if P else None
                    if pts is not None and F:
                        pts[0, 0] = np.nan
                    ana = rng.normal(0, 100, (F * S, A)).astype(np.float32) if A else None
                    try:
                        buf = io.BytesIO()
                        kw = {}
                        if P == 0:
                            kw["analog_samples_per_frame"] = S
                        write(buf, pts, analogs=ana, point_rate=50.0,
                              analog_rate=50.0 * S if A else None, storage=storage,
                              processor=proc, **kw)
                        out[f"gen-{proc}-{storage}-{kind}"] = buf.getvalue()
                    except Exception:
                        continue
        out.update(_semantic_seeds(write, rng))
    # hand-built shapes the writer never makes
    for fmt in ("intel", "dec", "mips"):
        P, F = 2, 3
        frame = b"".join(i16(v, fmt) for v in (10, 20, 30, 0x0105) * P)
        recs = point_params(P, F, 0.5, 100.0, fmt)
        out[f"raw-{fmt}-int"] = raw_c3d(recs, fmt=fmt, points=P, last=F, scale=0.5,
                                        rate=100.0, data=frame * F)
    recs = point_params(1, 2, -1.0, 60.0)
    fl = struct.pack("<4f", 1.0, 2.0, 3.0, 32767.0) + struct.pack("<4f", 0, 0, 0, 65535.0)
    out["raw-w4-odd"] = raw_c3d(recs, points=1, last=2, data=fl)
    out["raw-no-params"] = raw_c3d(b"", points=1, last=2, block_count=0, data=fl)
    out["raw-proc-unknown"] = raw_c3d(recs, proc=0, points=1, last=2, data=fl)
    orphan = param("NAMES", 7, -1, (4, 2), b"ABCDEFGH") + recs
    out["raw-orphan"] = raw_c3d(orphan, points=1, last=2, data=fl)
    last0 = recs + param("END", 1, 2, (), i16(1), offset=0)
    out["raw-offset-zero"] = raw_c3d(last0, points=1, last=2, data=fl)
    nodesc = (b"\x05\xffPOINT" + i16(2) + recs[len(group("POINT", 1, b"points")):])
    out["raw-no-desc-len"] = raw_c3d(nodesc, points=1, last=2, data=fl)
    many = recs + param("DIMS", 1, 1, (1,) * 9, b"\x07") + param("EMPTY", 1, 4, (3, 0, 2), b"")
    out["raw-many-dims"] = raw_c3d(many, points=1, last=2, data=fl)
    big = point_params(255, 65535, -1.0, 100.0, frames_real=False)
    out["raw-huge-claim"] = raw_c3d(big, points=65535, last=65535, analog=65535, samples=1)
    huge_real = point_params(3, 4_000_000_000, -1.0, 100.0, frames_real=True)
    out["raw-4e9-frames"] = raw_c3d(huge_real, points=65535, last=65535)
    ana = (group("ANALOG", 2, b"analog") + param("USED", 2, 2, (), i16(2))
           + param("SCALE", 2, 4, (1,), real(0.5)) + param("OFFSET", 2, 2, (2,), i16(-32768) * 2)
           + param("FORMAT", 2, -1, (8,), b"UNSIGNED") + param("RATE", 2, 4, (), real(100.0)))
    a_frames = b"".join(i16(v) for v in (1, 2, 3, 4) * 3)
    out["raw-analog-unsigned"] = raw_c3d(point_params(0, 3, 1.0, 50.0) + ana, analog=4,
                                         samples=2, last=3, scale=1.0, data=a_frames)
    return out


def _plate_parameters(kind: int, channels: int) -> dict:
    from c3dlazy.writer import ParamSpec
    corners = [232.0, 254, 0, -232, 254, 0, -232, -254, 0, 232, -254, 0]
    plate = {"USED": ParamSpec(1, "int"), "TYPE": ParamSpec([kind], "int"),
             "ZERO": ParamSpec([1, 4], "int"),
             "CHANNEL": ParamSpec(list(range(1, channels + 1)), "int", dims=(channels, 1)),
             "CORNERS": ParamSpec(corners, "float", dims=(3, 4, 1)),
             "ORIGIN": ParamSpec([0.0, 0.0, -40.0], "float", dims=(3, 1))}
    if kind == 4:
        cal = [1.0 if i % 7 == 0 else 0.01 for i in range(36)]
        plate["CAL_MATRIX"] = ParamSpec(cal, "float", dims=(6, 6, 1))
    return {"FORCE_PLATFORM": plate}


def _semantic_seeds(write, rng) -> dict[str, bytes]:
    """Files with force platforms (types 2, 3, 4), a rotation section and events, in every
    number format: the fuzzer reaches those decoders only from inputs that have them."""
    import numpy as np
    out: dict[str, bytes] = {}
    frames, S = 8, 2
    pts = rng.normal(0, 300, (frames, 1, 3)).astype(np.float32)
    for proc in ("intel", "dec", "mips"):
        for kind, channels in ((2, 6), (3, 8), (4, 6)):
            ana = rng.normal(0, 20, (frames * S, channels)).astype(np.float32)
            ana[:, 2] += 300                               # Fz loaded: COP computed
            buf = io.BytesIO()
            try:
                write(buf, pts, analogs=ana, point_rate=50.0, analog_rate=100.0,
                      analog_samples_per_frame=S, parameters=_plate_parameters(kind, channels),
                      processor=proc, point_labels=["M"])
            except Exception:
                continue
            out[f"gen-{proc}-plate-type{kind}"] = buf.getvalue()
        m = rng.normal(0, 1, (frames * 2, 2, 4, 4))
        m[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        m[3, 1] = np.nan                                  # one invalid rotation
        buf = io.BytesIO()
        try:
            write(buf, pts, point_rate=50.0, rotations=m, rotation_ratio=2, processor=proc,
                  events=[("RHS", 0.02), ("LTO", 0.1, False)])
        except Exception:
            continue
        out[f"gen-{proc}-rotations-events"] = buf.getvalue()
    return out


def from_corpus(max_seed: int = MAX_SEED) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    if not CORPUS.is_dir():
        return out
    for p in sorted(CORPUS.rglob("*")):
        if not p.is_file() or p.suffix.lower() != ".c3d" or "expected" in p.parts:
            continue
        data = p.read_bytes()
        name = "corpus-" + "-".join(p.relative_to(CORPUS).with_suffix("").parts)[-60:]
        name = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
        if len(data) <= max_seed:
            out[name] = data
        else:
            out[name + "-head"] = data[:max_seed]
    return out


def section_of(data: bytes) -> tuple[bytes, str] | None:
    """The parameter section of a file (up to 255 blocks or the data start) and its format."""
    if len(data) < 2 or data[0] < 1:
        return None
    base = (data[0] - 1) * BLOCK
    if base + 4 > len(data):
        return None
    proc = data[base + 3]
    fmt = {84: "intel", 85: "dec", 86: "mips"}.get(proc, "intel")
    end = min(len(data), base + 255 * BLOCK)
    ds = int.from_bytes(data[16:18], "big" if fmt == "mips" else "little")
    if ds > data[0] and (ds - 1) * BLOCK < end:
        end = (ds - 1) * BLOCK
    return data[base:end], fmt


def build(out: Path = WORK / "seeds", *, quiet: bool = False) -> dict[str, int]:
    """Write the seeds: ``out/files/*.c3d`` (full-file targets), ``out/params/*`` (walk)."""
    from fuzz.promise import params_input
    files = out / "files"
    params = out / "params"
    files.mkdir(parents=True, exist_ok=True)
    params.mkdir(parents=True, exist_ok=True)
    seeds = {**from_corpus(), **generated()}
    seen: set[str] = set()
    n_files = n_params = 0
    for name, data in sorted(seeds.items()):
        h = hashlib.sha1(data).hexdigest()[:10]
        if h in seen:
            continue
        seen.add(h)
        (files / f"{name}.c3d").write_bytes(data)
        n_files += 1
        sec = section_of(data)
        if sec is not None:
            s, fmt = sec
            for mode in ("lenient", "strict"):
                (params / f"{name}-{mode}").write_bytes(params_input(s, fmt, mode))
                n_params += 1
    if not quiet:
        print(f"seeds: {n_files} files in {files}, {n_params} parameter sections in {params}")
    return {"files": n_files, "params": n_params}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=WORK / "seeds")
    args = ap.parse_args(argv)
    build(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
