"""c3dlazy next to a plain-numpy baseline (and ezc3d, py-c3d, sqzc3d) on one file, as ratios.

The baseline is the plain numpy reader of issue 14: ``np.memmap`` of the data section with
a structured frame dtype, one conversion of the point and analog words to float32, the
point scale (integer files), NaN for invalid points (fourth word < 0) and the analog
offset and factor. It decodes no residuals or camera masks. For DEC reals its one
conversion is the plain numpy one (swap the 16-bit halves, read as IEEE, times 0.25: exact
for every normal value; it ignores exponents 0-2 and 255, which these files do not hold).
Reading the VAX patterns as if they were IEEE (an earlier version of this baseline) gives
wrong values *and* a wrong validity mask (no point is invalid), so it did less work than
any correct reader can. Ratios are wall time over that
baseline measured in the same run on the same file (lower is better); every figure is the
best of ``--repeat`` runs, c3dlazy and baseline interleaved so that load drift cancels.
Peers (and c3dlazy itself for the peak-RSS columns) run in a fresh process each.

    python benchmarks/compare.py                          # issue 14 files, every processor
    python benchmarks/compare.py --kinds intel-float --repeat 9 --peers none
    python benchmarks/compare.py --kinds intel-float --frames 670000 --peers sqzc3d  # 2 GB

Machines here are shared: absolute times mean little, only the ratios of one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))   # this checkout's c3dlazy, also when run as a script

import c3dlazy  # noqa: E402
from c3dlazy import _accel, parallel  # noqa: E402

KINDS = ("intel-float", "intel-int", "mips-float", "mips-int", "dec-float", "dec-int")
PEERS = ("ezc3d", "c3d", "sqzc3d")
WINDOW = 1000


# ----------------------------------------------------------------------------- test files
def make_file(path: Path, kind: str, mb: float | None = None, *, frames: int | None = None,
              points: int = 160, channels: int = 16, samples: int = 10) -> None:
    """A capture of ``frames`` frames (or about ``mb`` MB), written in bounded memory."""
    proc, storage = kind.split("-")
    word = 4 if storage == "float" else 2
    fb = (4 * points + channels * samples) * word
    if frames is None:
        frames = max(1, int((mb or 1) * 1024 * 1024) // fb)
    rng = np.random.default_rng(0)
    chunk = max(1, min(frames, (8 << 20) // fb))
    with c3dlazy.Writer(path, n_points=points, n_analog=channels,
                        analog_samples_per_frame=samples, point_rate=100.0, storage=storage,
                        scale=0.1 if storage == "int" else -1.0, processor=proc,
                        analog_scale=0.5 if storage == "int" else None,
                        analog_offset=0 if storage == "int" else None) as w:
        for lo in range(0, frames, chunk):
            n = min(chunk, frames - lo)
            pts = rng.uniform(-2000, 2000, (n, points, 3)).astype(np.float32)
            pts[rng.random((n, points)) < 0.05] = np.nan
            ana = rng.integers(-2000, 2000, (n * samples, channels)).astype(np.float32)
            w.write_frames(pts, analogs=ana)


# ----------------------------------------------------------------------------- the baseline
def baseline(path: Path, f: c3dlazy.C3DFile, lo: int = 0, n: int | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Frames ``[lo, lo + n)`` the plain numpy way: (points (n,P,3), analogs (n*S, A))."""
    lay = f.layout
    cal = f.calibration
    n = lay.frame_count - lo if n is None else n
    S, A = lay.analog_samples_per_frame, lay.analog_channel_count
    rec = _mapped_records(path, f, lo, n)
    vax = lay.number_format.vax and lay.storage == "float"
    p = _plain_vax(rec["p"]) if vax else rec["p"].astype(np.float32)
    xyz = p[..., :3]
    if lay.storage == "int":
        xyz = xyz * np.float32(lay.scale)
    xyz[p[..., 3] < 0] = np.nan
    a = _plain_vax(rec["a"]) if vax else rec["a"].astype(np.float32)
    a = a.reshape(n * S, A)
    a -= cal.offset.astype(np.float32)
    a *= cal.factor.astype(np.float32)
    return xyz, a


def _plain_vax(u: np.ndarray) -> np.ndarray:
    """VAX F words as float32 the plain numpy way (exact for VAX exponents 3..254)."""
    return ((u >> 16) | (u << 16)).view("<f4") * np.float32(0.25)


def _one_thread(fn):
    parallel.set_decode_threads(1)
    try:
        return fn()
    finally:
        parallel.set_decode_threads(None)


def with_numpy_path(fn):
    """``fn`` with the numpy decode path (the reference) instead of the compiled kernels."""
    previous = _accel.use_kernels(False)
    try:
        return fn()
    finally:
        _accel.use_kernels(previous)


def _mapped_records(path: Path, f: c3dlazy.C3DFile, lo: int = 0, n: int | None = None
                    ) -> np.ndarray:
    """Frames ``[lo, lo + n)`` mapped as records of raw words (points, analogs); DEC reals
    as their ``<u4`` patterns."""
    lay = f.layout
    fmt = lay.number_format
    word = fmt.int16 if lay.storage == "int" else fmt.float32
    P, S, A = lay.point_count, lay.analog_samples_per_frame, lay.analog_channel_count
    return np.memmap(path, dtype=np.dtype([("p", word, (P, 4)), ("a", word, (S, A))]),
                     mode="r", offset=lay.frame_offset(lo),
                     shape=(lay.frame_count - lo if n is None else n,))


def _plain_walk(path: Path) -> tuple[bytes, bytes, bytes, dict, dict]:
    """Block 1, the parameter section, one walk of its records: where each record is."""
    with open(path, "rb") as fh:
        head = fh.read(512)
        fh.seek((head[0] - 1) * 512)
        start = fh.read(4)
        sec = fh.read(start[2] * 512 - 4)
    big = start[3] == 86
    groups: dict[bytes, int] = {}
    params: dict[tuple[int, bytes], int] = {}
    i = 0
    while i + 4 <= len(sec):
        nlen = abs(int.from_bytes(sec[i:i + 1], "little", signed=True))
        gid = int.from_bytes(sec[i + 1:i + 2], "little", signed=True)
        j = i + 2 + nlen
        step = int.from_bytes(sec[j:j + 2], "big" if big else "little")
        if gid < 0:
            groups[sec[i + 2:j].upper()] = -gid
        else:
            params[(gid, sec[i + 2:j].upper())] = j + 2
        if nlen == 0 or step == 0:
            break
        i = j + step
    return head, start, sec, groups, params


def baseline_open_names(path: Path) -> int:
    """The floor of a header parse: the walk of the record names, no value decoded."""
    return len(_plain_walk(path)[4])


#: what the baseline's read maps and calibrates the frames with (besides the header words)
BASELINE_PARAMETERS = ("POINT:USED", "POINT:SCALE", "POINT:RATE", "POINT:DATA_START",
                       "POINT:FRAMES", "ANALOG:USED", "ANALOG:RATE", "ANALOG:GEN_SCALE",
                       "ANALOG:SCALE", "ANALOG:OFFSET")


def baseline_open(path: Path) -> dict[str, Any]:
    """The plain header parse of the baseline: the walk, then the numbers its read uses
    (header words, the :data:`BASELINE_PARAMETERS` it finds), checked for nothing; written
    lean (struct for single numbers, numpy for arrays and VAX reals, as its read does)."""
    head, start, sec, groups, params = _plain_walk(path)
    vax = start[3] == 85
    o = ">" if start[3] == 86 else "<"
    real = "<u4" if vax else o + "f4"
    out: dict[str, Any] = {"words": struct.unpack_from(o + "10H", head, 2)}
    if vax:
        out["scale"], out["rate"] = _plain_vax(np.frombuffer(head, real, 3, 12)[[0, 2]])
    else:
        out["scale"], out["rate"] = struct.unpack_from(o + "f4xf", head, 12)
    for key in BASELINE_PARAMETERS:
        group, name = key.encode().split(b":")
        at = params.get((groups.get(group, 0), name))
        if at is None:
            continue
        typ = int.from_bytes(sec[at:at + 1], "little", signed=True)
        nd = sec[at + 1]
        at += 2 + nd
        if nd == 0 and (typ in (1, 2) or (typ == 4 and not vax)):
            out[key] = struct.unpack_from(o + {1: "b", 2: "h", 4: "f"}[typ], sec, at)[0]
            continue
        count = math.prod(sec[at - nd:at])
        v = np.frombuffer(sec, {-1: "S1", 1: "i1", 2: o + "i2", 4: real}[typ], count, at)
        out[key] = _plain_vax(v) if typ == 4 and vax else v
    return out


def best(fns, repeat: int) -> list[float]:
    """Best time of each function, the functions run interleaved ``repeat`` times."""
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t)
    return [min(t) for t in times]


# ----------------------------------------------------------------------------- c3dlazy tasks
def _into(f: c3dlazy.C3DFile, repeat: int) -> float:
    """Best time to re-read points and analogs into the same two caller buffers."""
    out_p = np.empty(f.points.shape, np.float32)
    out_a = np.empty(f.analogs.shape, np.float32)
    (t,) = best([lambda: (f.points.read(out=out_p), f.analogs.read(out=out_a))], repeat)
    return t


def run_local(path: Path, repeat: int) -> dict[str, float]:
    """Every task of issue 14 for c3dlazy, against the baseline, in this process.

    Windows and selections run first, on a freshly opened file (as a reader that opens a
    file for a window would), then the whole-file reads; big buffers are freed between.
    """
    r: dict[str, float] = {}
    with c3dlazy.open(path) as f:
        F, S = f.frame_count, f.analog_samples_per_frame
        file_bytes = F * f.layout.frame_bytes
        r["file_mb"] = (file_bytes + f.layout.data_offset) / 1e6
        n = min(WINDOW, F)
        # the two readers must agree, or the ratios compare different work
        bx, ba = baseline(path, f)
        np.testing.assert_array_equal(bx, np.asarray(f.points))
        np.testing.assert_allclose(ba, np.asarray(f.analogs), rtol=1e-6, atol=1e-6)
        del bx, ba
        ratios = []
        for lo in (0, (F - n) // 2, F - n):
            b, c = best([lambda lo=lo: baseline(path, f, lo, n),
                         lambda lo=lo: (f.points[lo:lo + n], f.analogs[lo * S:(lo + n) * S])],
                        repeat)
            ratios.append(c / b)
        r["win_start"], r["win_mid"], r["win_end"] = ratios
        def whole():
            return np.asarray(f.points), np.asarray(f.analogs)

        def stream():
            return [None for _ in f.iter_chunks()]

        base, read_all, pts, ana = best([
            lambda: baseline(path, f), whole,
            lambda: np.asarray(f.points), lambda: np.asarray(f.analogs)], repeat)
        r["kernels"] = _accel.kernels() is not None
        if r["kernels"]:      # the numpy path (the reference) in the same run
            b, k_all, np_all, k_stream, np_stream = best([
                lambda: baseline(path, f), whole, lambda: with_numpy_path(whole), stream,
                lambda: with_numpy_path(stream)], repeat)
            r["numpy_read_all"], r["numpy_read_vs_kernels"] = np_all / b, np_all / k_all
            r["numpy_stream"], r["numpy_stream_vs_kernels"] = np_stream / b, np_stream / k_stream
        # what the second core gives: the same read with decoding kept in one thread
        (one_thread,) = best([lambda: _one_thread(
            lambda: (np.asarray(f.points), np.asarray(f.analogs)))], repeat)
        r["threads"] = parallel.decode_threads()
        r["one_thread_vs_default"] = one_thread / read_all
        r["baseline_s"] = base
        r["read_all_s"] = read_all
        r["read_all"] = read_all / base
        sp, sa = best([lambda: f.points[:, [3, 7]], lambda: f.analogs[:, 0]], repeat)
        # the floors: plain numpy copies of the mapped bytes (what the memory traffic costs)
        raw = _mapped_records(path, f)
        copy_all, copy_ana, copy_col = best([
            lambda: np.array(raw), lambda: np.array(raw["a"]),
            lambda: np.array(raw["a"][:, :, 0])], repeat)
        r["floor_copy"] = copy_all / base
        r["floor_read_vs_copy"] = read_all / copy_all
        r["floor_col_vs_ana"] = copy_col / copy_ana
        r["sel_pts_vs_whole"] = sp / pts
        r["sel_ana_vs_whole"] = sa / ana
        r["sel_pts_share"] = 2 / max(1, f.point_count)
        r["sel_ana_share"] = 1 / max(1, f.analog_channel_count)
        into = _into(f, repeat)
        r["into_ratio"] = into / base
        r["into_gbs"] = file_bytes / into / 1e9
        b, c = best([lambda: baseline(path, f), stream], repeat)
        r["stream"] = c / b
    # the same header and parameter section in front of 10 GB (sparse: no disk used)
    sparse = path.with_name(path.stem + "-sparse10g.c3d")
    with open(path, "rb") as src, open(sparse, "wb") as dst:
        dst.write(src.read(f.layout.data_offset))
    os.truncate(sparse, 10 * 2 ** 30)
    try:
        bo, bn, co, cs = best([lambda: baseline_open(path), lambda: baseline_open_names(path),
                               lambda: c3dlazy.open(path).close(),
                               lambda: c3dlazy.open(sparse, mode="lenient").close()], repeat * 5)
    finally:
        os.unlink(sparse)
    r["open_ratio"] = co / bo
    r["open_names_ratio"] = co / bn
    r["open_ms"] = co * 1e3
    r["open_sparse_ms"] = cs * 1e3
    return r


# ----------------------------------------------------------------------------- fresh processes
CHILD = r'''
import json, resource, sys, time
import numpy as np
tool, task, path = sys.argv[1:4]
frames, window = int(sys.argv[4]), int(sys.argv[5])
mid = max(0, (frames - window) // 2)
mod = __import__(tool)          # imported before the clock starts
t = time.perf_counter()
if tool == "c3dlazy":
    with mod.open(path) as f:
        S = f.analog_samples_per_frame
        if task == "read_all":
            np.asarray(f.points); np.asarray(f.analogs)
        elif task == "window":
            f.points[mid:mid + window]; f.analogs[mid * S:(mid + window) * S]
        else:
            for _ in f.iter_chunks():
                pass
elif tool == "ezc3d":
    c = mod.c3d(path)
    pts, ana = c["data"]["points"], c["data"]["analogs"]
    if task == "window":
        pts[:, :, mid:mid + window].copy()
elif tool == "c3d":
    with open(path, "rb") as fh:
        reader = mod.Reader(fh)
        keep = []
        for i, frame in enumerate(reader.read_frames()):
            if task == "window":
                if i >= mid + window:
                    break
                if i >= mid:
                    keep.append(frame)
            elif task == "read_all":
                keep.append(frame)
elif tool == "sqzc3d":
    if task == "read_all":
        v = mod.read(path); v.points; v.analogs
    elif task == "window":
        v = mod.read(path, start_frame=mid, frame_count=window); v.points; v.analogs
    else:
        for lo in range(0, frames, 1024):
            v = mod.read(path, start_frame=lo, frame_count=min(1024, frames - lo))
            v.points; v.analogs
dt = time.perf_counter() - t
# VmHWM: this process's own peak (ru_maxrss would carry the forking parent's over exec)
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")]
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
rss = (int(hwm[0].split()[1]) if hwm else peak) / 1024
print(json.dumps({"s": dt, "rss_mib": rss}))
'''


def run_fresh(tool: str, task: str, path: Path, frames: int, timeout: float = 300.0,
              mem_gib: float = 6.0) -> dict[str, float] | str:
    """One task in a fresh interpreter (address space capped): its time and peak RSS."""
    def cap() -> None:
        lim = int(mem_gib * 2 ** 30)
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))

    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    try:
        done = subprocess.run([sys.executable, "-c", CHILD, tool, task, str(path), str(frames),
                               str(WINDOW)], capture_output=True, text=True, timeout=timeout,
                              preexec_fn=cap, env=env)
    except subprocess.TimeoutExpired:
        return f"> {timeout:.0f} s"
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
        return "fails: " + last[:60]
    return json.loads(done.stdout.strip().splitlines()[-1])


def available(tool: str) -> bool:
    try:
        __import__(tool)
    except Exception:
        return False
    return True


# ----------------------------------------------------------------------------- report
def report(kind: str, path: Path, repeat: int, peers: list[str], fresh_repeat: int
           ) -> dict[str, float]:
    r = run_local(path, repeat)
    with c3dlazy.open(path) as f:
        frames = f.frame_count
        base_s = r["baseline_s"]
        n = min(WINDOW, frames)
        (win_base,) = best([lambda: baseline(path, f, (frames - n) // 2, n)], repeat)
    print(f"\n== {kind}: {path.name}, {r['file_mb']:.0f} MB, {frames} frames; "
          f"baseline read {base_s * 1e3:.1f} ms, window {win_base * 1e3:.2f} ms")
    print(f"  read all (points + analogs)       {r['read_all']:.2f}x")
    print(f"  read all in one thread / in {r['threads']:.0f} (the default)  "
          f"{r['one_thread_vs_default']:.2f}")
    if r["kernels"]:
        print(f"  numpy path (no kernels): read all {r['numpy_read_all']:.2f}x, stream "
              f"{r['numpy_stream']:.2f}x; over the kernels: {r['numpy_read_vs_kernels']:.2f} / "
              f"{r['numpy_stream_vs_kernels']:.2f}")
    else:
        print("  decode loops: numpy (c3dlazy._kernels not built or disabled)")
    print(f"  into out= buffers, re-read        {r['into_ratio']:.2f}x  "
          f"{r['into_gbs']:.2f} GB/s of file bytes")
    print(f"  1000-frame window start/mid/end   {r['win_start']:.2f} / {r['win_mid']:.2f} / "
          f"{r['win_end']:.2f}x")
    print(f"  stream all (iter_chunks)          {r['stream']:.2f}x")
    print(f"  points[:, [3, 7]] vs whole points {r['sel_pts_vs_whole']:.3f} "
          f"(returns {r['sel_pts_share']:.3f} of it)")
    print(f"  analogs[:, 0] vs whole analogs    {r['sel_ana_vs_whole']:.3f} "
          f"(returns {r['sel_ana_share']:.3f} of it; a numpy copy of that column of the "
          f"mapped records costs {r['floor_col_vs_ana']:.3f} of a copy of the analog block)")
    print(f"  floor: numpy copy of the data section into fresh memory {r['floor_copy']:.2f}x "
          f"(c3dlazy read all = {r['floor_read_vs_copy']:.2f} of that copy)")
    print(f"  open                              {r['open_ratio']:.2f}x the plain header "
          f"parse ({r['open_names_ratio']:.2f}x its walk of the names alone), "
          f"{r['open_ms']:.3f} ms; 10 GB sparse file {r['open_sparse_ms']:.3f} ms")
    tools = ["c3dlazy"] + [p for p in peers if available(p)]
    missing = [p for p in peers if not available(p)]
    if missing:
        print(f"  not installed: {', '.join(missing)}")
    print(f"  fresh process (best of {fresh_repeat}): ratio to the baseline, peak RSS")
    for tool in tools:
        cells = []
        for task, ref in (("read_all", base_s), ("window", win_base), ("stream", base_s)):
            if tool in ("ezc3d",) and task == "stream":
                cells.append(f"{task} n/a")
                continue
            got = [run_fresh(tool, task, path, frames) for _ in range(fresh_repeat)]
            ok = [g for g in got if isinstance(g, dict)]
            if not ok:
                cells.append(f"{task} {got[0]}")
                continue
            s = min(g["s"] for g in ok)
            rss = max(g["rss_mib"] for g in ok)
            cells.append(f"{task} {s / ref:.2f}x {rss:.0f} MiB")
        print(f"    {tool:<8} " + "  |  ".join(cells))
    return r


def print_processor_ratios(paths: dict[str, Path], repeat: int) -> None:
    """Issue 14: a DEC file within 1.5x of the Intel file of the same layout (read all).

    The files' read-all times are measured interleaved, in rounds (their ratio is taken
    within one round: a shared machine's load changes between the per-file reports)."""
    files = {k: c3dlazy.open(p) for k, p in paths.items()}
    try:
        fns = [lambda f=f: (np.asarray(f.points), np.asarray(f.analogs))
               for f in files.values()]
        rounds = [dict(zip(files, best(fns, repeat), strict=True)) for _ in range(3)]
    finally:
        for f in files.values():
            f.close()
    for storage in ("float", "int"):
        for proc in ("dec", "mips"):
            a, b = f"{proc}-{storage}", f"intel-{storage}"
            if a in files and b in files:
                got = " / ".join(f"{t[a] / t[b]:.2f}" for t in rounds)
                print(f"  {proc} {storage} read all / intel {storage} read all (c3dlazy, "
                      f"interleaved, 3 rounds): {got}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=30000)
    ap.add_argument("--mb", type=float, default=None, help="file size instead of --frames")
    ap.add_argument("--points", type=int, default=160)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--fresh-repeat", type=int, default=2)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--peers", default=",".join(PEERS), help="comma list, or 'none'")
    ap.add_argument("--dir", default=None, help="keep the generated files here")
    args = ap.parse_args()
    folder = Path(args.dir or tempfile.mkdtemp(prefix="c3dlazy-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    peers = [] if args.peers == "none" else [p for p in args.peers.split(",") if p]
    print(f"c3dlazy {c3dlazy.__version__ if hasattr(c3dlazy, '__version__') else ''} "
          f"numpy {np.__version__}, {os.cpu_count()} cpus; files in {folder}; "
          f"best of {args.repeat}, interleaved; ratios = tool / plain numpy (lower is better)")
    paths: dict[str, Path] = {}
    try:
        for kind in args.kinds.split(","):
            frames = args.frames
            if args.mb:
                word = 4 if kind.endswith("float") else 2
                frames = max(1, int(args.mb * 1e6) // ((4 * args.points + 160) * word))
            paths[kind] = path = folder / f"{kind}-{frames}x{args.points}.c3d"
            if not path.exists():
                make_file(path, kind, frames=frames, points=args.points)
            report(kind, path, args.repeat, peers, args.fresh_repeat)
        print()
        print_processor_ratios(paths, args.repeat)
    finally:
        if not args.dir:
            for path in paths.values():
                path.unlink(missing_ok=True)
            os.rmdir(folder)


if __name__ == "__main__":
    main()
