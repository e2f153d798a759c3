"""The ``c3dlazy`` command: ``info``, ``params``, ``validate`` (public API only)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import C3DError
from . import open as c3d_open

__all__ = ["main", "sample_path"]


def sample_path() -> Path:
    """Path of the small sample file shipped with the package."""
    return Path(str(resources.files("c3dlazy") / "data" / "sample.c3d"))


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.ravel(order="F").tolist()]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    return v


def _info(f) -> dict[str, Any]:
    h = f.header
    return {
        "file": f.name,
        "processor": f.processor,
        "storage": f.storage,
        "frames": f.frame_count,
        "first_frame": f.first_frame,
        "points": f.point_count,
        "point_rate": f.point_rate,
        "analog_channels": f.analog_channel_count,
        "analog_samples_per_frame": f.analog_samples_per_frame,
        "analog_rate": f.analog_rate,
        "duration_s": (f.frame_count / f.point_rate) if f.point_rate else None,
        "groups": len(f.groups),
        "parameters": len(f.parameters),
        "header_events": [list(e) for e in h.events],
        "point_labels": f.point_labels,
        "analog_labels": f.analog_labels,
        "interpretation": dict(f.interpretation),
        "diagnostics": [d.as_dict() for d in f.diagnostics],
    }


def _print_info(info: dict[str, Any]) -> None:
    print(f"{info['file']}")
    print(f"  format      {info['processor']} / {info['storage']}")
    dur = f" ({info['duration_s']:.3f} s)" if info["duration_s"] else ""
    print(f"  frames      {info['frames']} from frame {info['first_frame']}{dur}")
    print(f"  points      {info['points']} at {info['point_rate']:g} Hz")
    print(f"  analog      {info['analog_channels']} channels x {info['analog_samples_per_frame']}"
          f" samples/frame at {info['analog_rate']:g} Hz")
    print(f"  parameters  {info['parameters']} in {info['groups']} groups")
    if info["point_labels"]:
        labels = ", ".join(info["point_labels"][:10])
        more = f" ... (+{len(info['point_labels']) - 10})" if len(info["point_labels"]) > 10 else ""
        print(f"  labels      {labels}{more}")
    if info["header_events"]:
        print(f"  events      {len(info['header_events'])} in the header")
    print(f"  data start  block {info['interpretation'].get('data_start')} "
          f"({info['interpretation'].get('data_start_source')}); frame count from "
          f"{info['interpretation'].get('frame_count_source')}")
    diags = info["diagnostics"]
    print(f"  diagnostics {len(diags)}")
    for d in diags[:20]:
        print(f"    {d['severity'].upper():5} {d['code']}: {d['message']}")
    if len(diags) > 20:
        print(f"    ... {len(diags) - 20} more (use --json)")


def _progress(done: int, total: int, start: float, stream) -> None:
    if not stream.isatty() or total <= 0:
        return
    frac = done / total
    bar = "#" * int(30 * frac)
    rate = done / max(time.perf_counter() - start, 1e-9)
    stream.write(f"\r  [{bar:<30}] {done}/{total} frames ({rate:,.0f}/s)")
    if done >= total:
        stream.write("\n")
    stream.flush()


def _validate(path: str, mode: str, chunk: int) -> dict[str, Any]:
    result: dict[str, Any] = {"file": path, "mode": mode, "ok": False}
    try:
        with c3d_open(path, mode=mode) as f:
            result["frames"] = f.frame_count
            start = time.perf_counter()
            done = 0
            invalid = 0
            for ch in f.iter_chunks(frames=chunk):
                done = ch.stop
                invalid += int(np.isnan(ch.points[..., 0]).sum())
                _progress(done, f.frame_count, start, sys.stderr)
            result["frames_read"] = done
            result["invalid_point_samples"] = invalid
            result["diagnostics"] = [d.as_dict() for d in f.diagnostics]
            result["ok"] = True
    except C3DError as exc:
        result["error"] = {"type": type(exc).__name__, "code": exc.code, "message": str(exc),
                           "where": exc.where, "offset": exc.offset}
    return result


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="c3dlazy", description="Inspect and check C3D files.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, helptext in (("info", "summary of a file"), ("params", "list all parameters"),
                           ("validate", "read every frame and report problems")):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("file", nargs="?", help="C3D file (omit with --sample)")
        p.add_argument("--sample", action="store_true",
                       help="use the small sample file shipped with c3dlazy")
        p.add_argument("--mode", choices=("strict", "lenient"), default="lenient")
        p.add_argument("--json", action="store_true", help="machine-readable output")
        if name == "validate":
            p.add_argument("--chunk", type=int, default=4096, help="frames per chunk")
    args = parser.parse_args(argv)
    path = str(sample_path()) if args.sample else args.file
    if not path:
        parser.error("give a file or --sample")

    if args.command == "validate":
        res = _validate(path, args.mode, args.chunk)
        if args.json:
            print(json.dumps(_jsonable(res), indent=2))
        else:
            state = "OK" if res["ok"] else "FAILED"
            print(f"{path}: {state}")
            if res["ok"]:
                print(f"  {res['frames_read']} frames read, {res['invalid_point_samples']} "
                      f"invalid point samples, {len(res['diagnostics'])} diagnostics")
                for d in res["diagnostics"][:20]:
                    print(f"    {d['severity'].upper():5} {d['code']}: {d['message']}")
            else:
                print(f"  {res['error']['message']}")
        return 0 if res["ok"] else 1

    try:
        with c3d_open(path, mode=args.mode) as f:
            if args.command == "info":
                info = _info(f)
                print(json.dumps(_jsonable(info), indent=2)) if args.json else _print_info(info)
            else:
                rows = []
                for key, param in f.parameters.items():
                    try:
                        value = param.value
                    except C3DError as exc:
                        value = f"<{exc.code}>"
                    rows.append({"key": key, "type": param.type, "dims": list(param.dims),
                                 "locked": param.locked, "offset": param.offset,
                                 "value": value, "description": param.description})
                if args.json:
                    print(json.dumps(_jsonable(rows), indent=2))
                else:
                    for r in rows:
                        v = repr(_jsonable(r["value"]))
                        v = v if len(v) <= 70 else v[:67] + "..."
                        dims = "x".join(map(str, r["dims"])) or "scalar"
                        print(f"{r['key']:<32} {r['type']:<5} {dims:<9} {v}")
    except C3DError as exc:
        print(f"c3dlazy: {path}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"c3dlazy: {exc}", file=sys.stderr)
        return 1
    return 0


def entry() -> int:  # pragma: no cover - console script wrapper
    """``c3dlazy`` console script: ``main`` with a quiet exit when the output pipe closes."""
    try:
        return main()
    except BrokenPipeError:
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(entry())
