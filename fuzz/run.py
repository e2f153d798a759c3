"""Fuzz campaign runner.

``python -m fuzz.run --smoke --seconds 8``
    CI: replay ``fuzz/regressions/`` through the promise checker (every source,
    both modes), then run each target for ``--seconds`` on a small seed set.
    Fails on any broken promise. About 5 x (seconds + 3) s in total.
``python -m fuzz.run --minutes 60``
    Long campaign: the minutes are split over the targets, which run one after
    the other (one libFuzzer process at a time), each with ``-rss_limit_mb`` and
    ``-timeout``, on a persistent corpus in ``fuzz/work/corpus/<target>``,
    restarted every ``--slice-seconds`` (atheris leaks non-bool comparison results).
    Prints and writes (``fuzz/work/campaign-*.json``) per target: executions,
    exec/s, coverage (``cov:``/``ft:``) at start and end, corpus growth and
    findings (``fuzz/work/artifacts/<target>/crash-*`` etc.).

Every run starts by building the seeds (:mod:`fuzz.seeds`) if ``fuzz/work/seeds``
is missing. Findings must be minimised (``-minimize_crash=1`` or by hand), saved
under ``fuzz/regressions/<short-name>.bin`` and fixed in the library.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
FUZZ = REPO / "fuzz"
WORK = FUZZ / "work"
REGRESSIONS = FUZZ / "regressions"
DICTIONARY = FUZZ / "dictionary.txt"
TARGETS = ("full", "stream", "params", "copy", "push")
SEED_KIND = {"full": "files", "stream": "files", "params": "params", "copy": "files",
             "push": "files"}
ARTIFACT_PREFIXES = ("crash-", "timeout-", "oom-", "leak-", "slow-unit-")

_STAT = re.compile(r"^#(\d+)\s+(\w+)\s+cov: (\d+) ft: (\d+)(?: corp: (\d+)/(\S+))?.*?"
                   r"(?:exec/s: (\d+))?(?: rss: (\d+)Mb)?")


def replay_regressions(verbose: bool = True) -> list[str]:
    """Replay every saved input; return the names of those that break a promise."""
    sys.path.insert(0, str(REPO))
    import warnings

    from fuzz import promise
    warnings.simplefilter("ignore")
    broken = []
    files = sorted(REGRESSIONS.glob("*.bin"))
    t0 = time.perf_counter()
    from fuzz import copy_promise
    for f in files:
        try:
            promise.replay(f)
            if f.name.startswith("copy-"):          # issue 15: the writer's promise too
                copy_promise.check_copy(f.read_bytes())
        except promise.PromiseBroken as exc:
            broken.append(f.name)
            print(f"REGRESSION BROKEN {f.name}: {exc.signature}\n{exc}", file=sys.stderr)
    if verbose:
        print(f"regressions: {len(files)} replayed, {len(broken)} broken "
              f"({time.perf_counter() - t0:.1f} s)")
    return broken


def ensure_seeds() -> Path:
    seeds = WORK / "seeds"
    if not (seeds / "files").is_dir() or not any((seeds / "files").iterdir()):
        sys.path.insert(0, str(REPO))
        from fuzz import seeds as seeds_mod
        seeds_mod.build(seeds)
    return seeds


def _prepare_corpus(target: str, seeds: Path, smoke: bool) -> tuple[Path, list[Path]]:
    """The writable corpus dir and the read-only seed dirs for one target."""
    src = seeds / SEED_KIND[target]
    if smoke:
        # a small, fixed seed set keeps the initial corpus pass to a second or two
        corpus = WORK / "smoke" / target
        if corpus.exists():
            shutil.rmtree(corpus)
        corpus.mkdir(parents=True)
        picked = sorted((p for p in src.iterdir() if p.stat().st_size <= 24 * 1024),
                        key=lambda p: (p.stat().st_size, p.name))
        step = max(1, len(picked) // 24)
        for p in picked[::step][:24]:
            shutil.copy(p, corpus / p.name)
        return corpus, []
    corpus = WORK / "corpus" / target
    corpus.mkdir(parents=True, exist_ok=True)
    return corpus, [src]


def parse_log(text: str) -> dict:
    """Coverage and speed figures from a libFuzzer log."""
    rows = []
    for line in text.splitlines():
        m = _STAT.match(line)
        if m:
            rows.append({"execs": int(m.group(1)), "event": m.group(2), "cov": int(m.group(3)),
                         "ft": int(m.group(4)),
                         "corpus": int(m.group(5)) if m.group(5) else None,
                         "exec_s": int(m.group(7)) if m.group(7) else None})
    stats = dict(re.findall(r"^stat::(\w+):\s+(\d+)", text, re.M))
    inited = next((r for r in rows if r["event"] == "INITED"), rows[0] if rows else None)
    last = rows[-1] if rows else None
    done = re.search(r"Done (\d+) runs in (\d+) second", text)
    out = {
        "start": inited,
        "end": last,
        "executions": int(stats.get("number_of_executed_units", last["execs"] if last else 0)),
        "exec_per_s": int(stats.get("average_exec_per_sec", 0)),
        "new_units": int(stats.get("new_units_added", 0)),
        "peak_rss_mb": int(stats.get("peak_rss_mb", 0)),
        "done": bool(done),
    }
    if done and not out["exec_per_s"]:
        out["exec_per_s"] = int(done.group(1)) // max(1, int(done.group(2)))
    return out


def run_target(target: str, seconds: int, *, smoke: bool, rss_limit_mb: int, timeout: int,
               max_len: int, extra: list[str], slice_seconds: int = 0) -> dict:
    """Fuzz one target for ``seconds``, restarted every ``slice_seconds`` (0: one run).

    Restarting bounds RSS: atheris keeps a reference to the result of every instrumented
    rich comparison that is not a bool (numpy arrays), ~50 KB per execution here. The
    corpus directory carries the progress from one slice to the next.
    """
    if not slice_seconds or slice_seconds >= seconds:
        return _run_slice(target, seconds, smoke=smoke, rss_limit_mb=rss_limit_mb,
                          timeout=timeout, max_len=max_len, extra=extra)
    parts = []
    left = seconds
    while left > 0:
        n = min(slice_seconds, left)
        parts.append(_run_slice(target, n, smoke=smoke, rss_limit_mb=rss_limit_mb,
                                timeout=timeout, max_len=max_len, extra=extra))
        left -= n
    first, last = parts[0], parts[-1]
    execs = sum(p["executions"] for p in parts)
    wall = sum(p["wall_s"] for p in parts)
    return {"target": target, "seconds": seconds, "slices": len(parts),
            "start": first["start"], "end": last["end"], "executions": execs,
            "exec_per_s": int(execs / max(1.0, sum(p["seconds"] for p in parts))),
            "new_units": sum(p["new_units"] for p in parts),
            "peak_rss_mb": max(p["peak_rss_mb"] for p in parts), "wall_s": round(wall, 1),
            "returncode": max(abs(p["returncode"]) for p in parts),
            "findings": [f for p in parts for f in p["findings"]],
            "log": [p["log"] for p in parts], "corpus_files": last["corpus_files"],
            "done": all(p["done"] for p in parts)}


def _run_slice(target: str, seconds: int, *, smoke: bool, rss_limit_mb: int, timeout: int,
               max_len: int, extra: list[str]) -> dict:
    seeds = ensure_seeds()
    corpus, seed_dirs = _prepare_corpus(target, seeds, smoke)
    art = WORK / "artifacts" / target
    art.mkdir(parents=True, exist_ok=True)
    logs = WORK / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    before = {p.name for p in art.iterdir()}
    log = logs / f"{target}-{'smoke' if smoke else 'campaign'}-{time.strftime('%Y%m%d-%H%M%S')}.log"
    while log.exists():
        log = log.with_name(log.stem + "x.log")
    cmd = [sys.executable, "-m", "fuzz.targets", target,
           f"-max_total_time={seconds}", f"-rss_limit_mb={rss_limit_mb}", f"-timeout={timeout}",
           f"-max_len={max_len}", f"-artifact_prefix={art}/", f"-dict={DICTIONARY}",
           "-print_final_stats=1", "-print_pcs=0", *extra, str(corpus), *map(str, seed_dirs)]
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               PYTHONWARNINGS="ignore")
    t0 = time.time()
    with open(log, "w") as fh:
        fh.write(" ".join(cmd) + "\n")
        fh.flush()
        proc = subprocess.run(cmd, cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT,
                              timeout=seconds * 2 + 600)
    wall = time.time() - t0
    text = log.read_text(errors="replace")
    res = parse_log(text)
    new = sorted(p for p in (q.name for q in art.iterdir()) if p not in before
                 and p.startswith(ARTIFACT_PREFIXES))
    res.update({"target": target, "seconds": seconds, "wall_s": round(wall, 1),
                "returncode": proc.returncode, "findings": new, "log": str(log),
                "corpus_files": sum(1 for _ in corpus.iterdir())})
    if proc.returncode != 0 and not new:
        tail = "\n".join(text.splitlines()[-40:])
        res["findings"] = [f"exit {proc.returncode} without artifact"]
        print(tail, file=sys.stderr)
    return res


def _fmt(res: dict) -> str:
    s, e = res.get("start") or {}, res.get("end") or {}
    return (f"{res['target']:7s} {res['executions']:>9d} execs  {res['exec_per_s']:>5d} exec/s  "
            f"cov {s.get('cov', '?')} -> {e.get('cov', '?')}  ft {s.get('ft', '?')} -> "
            f"{e.get('ft', '?')}  corpus {s.get('corpus', '?')} -> {e.get('corpus', '?')}  "
            f"rss {res['peak_rss_mb']} MB  findings {len(res['findings'])} "
            f"{' '.join(res['findings'])}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="c3dlazy fuzz campaign runner")
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--smoke", action="store_true", help="CI: replay + a few seconds per target")
    mode.add_argument("--minutes", type=float,
                      help="long campaign, total minutes (split over targets)")
    ap.add_argument("--seconds", type=int, default=8, help="smoke: seconds per target")
    ap.add_argument("--targets", default=",".join(TARGETS))
    ap.add_argument("--rss-limit-mb", type=int, default=2048)
    ap.add_argument("--timeout", type=int, default=20, help="libFuzzer -timeout per input (s)")
    ap.add_argument("--max-len", type=int, default=32 * 1024)
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument("--slice-seconds", type=int, default=150,
                    help="restart each target this often (bounds atheris' RSS growth)")
    ap.add_argument("libfuzzer_args", nargs="*", help="extra libFuzzer flags (after --)")
    args = ap.parse_args(argv)
    targets = [t for t in args.targets.split(",") if t]
    for t in targets:
        if t not in TARGETS:
            ap.error(f"unknown target {t!r}")
    failed = False
    if not args.no_replay:
        failed = bool(replay_regressions())
    try:
        import atheris  # noqa: F401
    except ImportError:
        print("atheris is not installed (pip install atheris): fuzzing skipped", file=sys.stderr)
        return 1 if failed else 0
    if args.smoke:
        per = args.seconds
    else:
        per = max(1, int(args.minutes * 60 / len(targets)))
    results = []
    for t in targets:
        res = run_target(t, per, smoke=args.smoke, rss_limit_mb=args.rss_limit_mb,
                         timeout=args.timeout, max_len=args.max_len, extra=args.libfuzzer_args,
                         slice_seconds=0 if args.smoke else args.slice_seconds)
        results.append(res)
        print(_fmt(res), flush=True)
        failed |= bool(res["findings"])
    kind = "smoke" if args.smoke else "long"
    out = WORK / f"campaign-{kind}-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.write_text(json.dumps(results, indent=2))
    print(f"summary written to {out}")
    if failed:
        print("FUZZ: broken promise(s) found; minimise, save under fuzz/regressions/ and fix",
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
