"""Batch runs of a vigil pipeline over many sequences, on Ray or a local process pool.

    python -m vigil.batch --engine ray|local --pipeline vista|cml|sonar --out OUT \\
        [--address ADDR] [--workers N] [--retries N] [--set KEY=VALUE ...] SEQ...

One task per sequence. Each worker process opens one :class:`vigil.Gpu` and reuses it for
every sequence it runs (on Ray a task asks for ``num_gpus=1`` when the cluster has GPUs,
else one CPU: lavapipe or the CPU reference). A task writes ``OUT/<sequence name>/``
exactly as ``vigil <pipeline> run SEQ --out OUT/<name>`` (``vigil sonar segment`` for
``sonar``) would; ``OUT/summary.csv`` gets one row per sequence.

Resumable: a sequence is *complete* when its marker ``OUT/.vigil-batch/<name>.json``
exists, names the same pipeline, sequence and flags, and every file it lists is still there
with the size it had. The marker is written last (atomically), after the CLI's own files,
so an interrupted run never looks complete; an incomplete output folder is removed and the
sequence is run again. A failed sequence is retried ``--retries`` times (default 1), then
listed as failed (with the CLI's message) in the summary and on stderr.

Progress: one line per finished sequence on stderr (a tqdm bar when tqdm is installed and
stderr is a terminal), then a final line on stdout::

    vigil.batch: 4 done, 1 failed, 0 skipped of 5 in 12.3 s (ray, 2 workers)

Exit status: 0 when nothing failed, 1 otherwise, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import shutil
import sys
import time
import traceback
from typing import Any, Dict, List, Optional, Sequence, Tuple

PIPELINES = ("vista", "cml", "sonar")
MARKER_DIR = ".vigil-batch"
SUMMARY_COLUMNS = [
    "name",
    "sequence",
    "pipeline",
    "status",
    "attempts",
    "seconds",
    "backend",
    "frames",
    "out",
    "error",
]

# ------------------------------------------------------------------------- worker side

_GPU = None


def _gpu():
    """The worker's one context (opened on its first task, then reused)."""
    global _GPU
    if _GPU is None:
        import vigil

        _GPU = vigil.Gpu()
    return _GPU


def _files_of(d: str) -> Dict[str, int]:
    out = {}
    for root, _, files in os.walk(d):
        for f in files:
            p = os.path.join(root, f)
            out[os.path.relpath(p, d)] = os.path.getsize(p)
    return dict(sorted(out.items()))


def _write_atomic(path: str, text: str) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def marker_path(out: str, name: str) -> str:
    return os.path.join(out, MARKER_DIR, f"{name}.json")


def _identity(pipeline: str, seq: str, flags: Dict[str, Any]) -> Dict[str, Any]:
    return {"pipeline": pipeline, "sequence": os.path.abspath(seq), "flags": flags}


def complete(out: str, name: str, pipeline: str, seq: str, flags: Dict[str, Any]) -> Optional[Dict[str, Any]]:
    """The marker of a complete output (see the module docs), else None."""
    try:
        with open(marker_path(out, name), encoding="utf-8") as f:
            m = json.load(f)
    except (OSError, ValueError):
        return None
    if {k: m.get(k) for k in ("pipeline", "sequence", "flags")} != _identity(pipeline, seq, flags):
        return None
    d = os.path.join(out, name)
    files = m.get("files")
    if not isinstance(files, dict) or not files:
        return None
    for rel, size in files.items():
        p = os.path.join(d, rel)
        if not os.path.isfile(p) or os.path.getsize(p) != size:
            return None
    return m


def run_one(pipeline: str, seq: str, out: str, name: str, flags: Dict[str, Any]) -> Dict[str, Any]:
    """Runs one sequence in this process (the task body); never raises."""
    import vigil

    t0 = time.perf_counter()
    dest = os.path.join(out, name)
    row: Dict[str, Any] = {"name": name, "sequence": seq, "pipeline": pipeline, "out": dest}
    try:
        # an incomplete folder (interrupted or failed run) is started afresh
        if os.path.exists(dest):
            shutil.rmtree(dest)
        g = _gpu()
        if pipeline == "vista":
            s = vigil.vista_run(seq, dest, gpu=g, **flags)
        elif pipeline == "cml":
            s = vigil.cml_run(seq, dest, gpu=g, **flags)
        elif pipeline == "sonar":
            s = vigil.segment_run([seq], dest, gpu=g, **flags)
        else:
            raise ValueError(f"unknown pipeline {pipeline!r}")
        marker = dict(_identity(pipeline, seq, flags))
        marker["summary"] = s
        marker["files"] = _files_of(dest)
        marker["backend"] = g.backend
        os.makedirs(os.path.join(out, MARKER_DIR), exist_ok=True)
        _write_atomic(marker_path(out, name), json.dumps(marker, indent=1, sort_keys=True))
        row.update(status="done", summary=s, backend=g.backend)
    except Exception as e:  # reported, not raised: the other sequences go on
        msg = str(e) or type(e).__name__
        if not isinstance(e, (ValueError, RuntimeError, OSError)):
            msg = "".join(traceback.format_exception_only(type(e), e)).strip()
        err = f"{type(e).__name__}: {msg}"
        summary = getattr(e, "summary", None)
        if summary is not None:
            row["summary"] = summary
            why = summary.get("skipped_reasons") or summary.get("errors") or summary.get("skipped")
            if why:
                err += " [" + "; ".join(map(str, why[:3])) + ("; ..." if len(why) > 3 else "") + "]"
        row.update(status="failed", error=err)
    row["seconds"] = time.perf_counter() - t0
    return row


# --------------------------------------------------------------------------------- engines


class LocalEngine:
    """A process pool (spawned workers: no device is inherited through fork)."""

    def __init__(self, workers: int):
        import concurrent.futures as cf
        import multiprocessing as mp

        self.workers = workers
        self._pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))

    def submit(self, *args):
        return self._pool.submit(run_one, *args)

    def wait_any(self, pending: List[Any]) -> Tuple[List[Any], List[Any]]:
        import concurrent.futures as cf

        done, rest = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
        return list(done), list(rest)

    def result(self, fut) -> Dict[str, Any]:
        return fut.result()

    def describe(self) -> str:
        return f"local, {self.workers} workers"

    def close(self) -> None:
        self._pool.shutdown()


class RayEngine:
    """Ray tasks; `address=None` starts a local instance on the loopback interface."""

    def __init__(self, address: Optional[str], workers: Optional[int], gpus_per_task: Optional[float]):
        import ray

        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(
                    num_cpus=workers or os.cpu_count() or 1,
                    include_dashboard=False,
                    _node_ip_address="127.0.0.1",
                    log_to_driver=False,
                )
                self.started = True
        res = ray.cluster_resources()
        if gpus_per_task is None:
            gpus_per_task = 1.0 if res.get("GPU", 0) >= 1 else 0.0
        self.gpus = gpus_per_task
        opts: Dict[str, Any] = {"max_retries": 0}
        if self.gpus > 0:
            opts["num_gpus"] = self.gpus
            opts["num_cpus"] = 0
        else:
            opts["num_cpus"] = 1
        self._task = ray.remote(**opts)(run_one)
        self.slots = int(res.get("GPU", 0) // self.gpus) if self.gpus > 0 else int(res.get("CPU", 1))

    def submit(self, *args):
        return self._task.remote(*args)

    def wait_any(self, pending: List[Any]) -> Tuple[List[Any], List[Any]]:
        done, rest = self.ray.wait(pending, num_returns=1)
        return list(done), list(rest)

    def result(self, ref) -> Dict[str, Any]:
        return self.ray.get(ref)

    def describe(self) -> str:
        kind = f"{self.gpus:g} GPU/task" if self.gpus > 0 else "1 CPU/task"
        return f"ray, {self.slots} slots, {kind}"

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


# ---------------------------------------------------------------------------------- driver


def sequence_names(seqs: Sequence[str]) -> List[str]:
    """Output folder names: the sequence folder's name, made unique with _2, _3, ...
    in command-line order (stable across resumed runs with the same arguments)."""
    seen: Dict[str, int] = {}
    names = []
    for s in seqs:
        base = os.path.basename(os.path.normpath(s)) or "sequence"
        n = base
        k = 2
        while n in seen:
            n = f"{base}_{k}"
            k += 1
        seen[n] = 1
        names.append(n)
    return names


class Progress:
    def __init__(self, total: int):
        self.total = total
        self.n = 0
        self.bar = None
        if sys.stderr.isatty():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit="seq", file=sys.stderr)
            except ImportError:
                pass

    def update(self, row: Dict[str, Any]) -> None:
        self.n += 1
        line = f"[{self.n}/{self.total}] {row['name']}: {row['status']}"
        if row.get("seconds") is not None and row["status"] != "skipped":
            line += f" ({row['seconds']:.1f} s)"
        if row.get("error"):
            line += f": {row['error']}"
        if self.bar is not None:
            self.bar.write(line, file=sys.stderr)
            self.bar.update(1)
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def write_summary(out: str, rows: List[Dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        s = r.get("summary") or {}
        w.writerow(
            {
                "name": r["name"],
                "sequence": r["sequence"],
                "pipeline": r["pipeline"],
                "status": r["status"],
                "attempts": r.get("attempts", 0),
                "seconds": f"{r.get('seconds', 0.0):.3f}",
                "backend": r.get("backend") or s.get("backend", ""),
                "frames": s.get("frames", ""),
                "out": r["out"],
                "error": r.get("error", ""),
            }
        )
    p = os.path.join(out, "summary.csv")
    _write_atomic(p, buf.getvalue())
    return p


def parse_set(items: Sequence[str]) -> Dict[str, Any]:
    flags: Dict[str, Any] = {}
    for it in items:
        k, eq, v = it.partition("=")
        k = k.strip().replace("-", "_")
        if not k:
            raise ValueError(f"--set {it!r}: expected KEY=VALUE or KEY")
        flags[k] = v if eq else True
    return flags


def run_batch(
    engine: str,
    pipeline: str,
    out: str,
    seqs: Sequence[str],
    *,
    address: Optional[str] = None,
    workers: Optional[int] = None,
    retries: int = 1,
    flags: Optional[Dict[str, Any]] = None,
    gpus_per_task: Optional[float] = None,
) -> Dict[str, Any]:
    """Runs the batch; returns {"rows", "done", "failed", "skipped", "wall_s", "engine"}."""
    if pipeline not in PIPELINES:
        raise ValueError(f"--pipeline {pipeline!r}: expected one of {', '.join(PIPELINES)}")
    if retries < 0:
        raise ValueError(f"--retries {retries}: must be >= 0")
    flags = dict(flags or {})
    for s in seqs:
        if not os.path.exists(s):
            raise ValueError(f"{s}: no such sequence")
    t0 = time.perf_counter()
    out = os.path.abspath(out)
    os.makedirs(out, exist_ok=True)
    names = sequence_names(seqs)
    seqs = [os.path.abspath(s) for s in seqs]
    rows: Dict[str, Dict[str, Any]] = {}
    todo = []
    prog = Progress(len(seqs))
    for seq, name in zip(seqs, names):
        m = complete(out, name, pipeline, seq, flags)
        if m is not None:
            row = {
                "name": name,
                "sequence": seq,
                "pipeline": pipeline,
                "status": "skipped",
                "attempts": 0,
                "seconds": 0.0,
                "summary": m.get("summary"),
                "backend": m.get("backend", ""),
                "out": os.path.join(out, name),
            }
            rows[name] = row
            prog.update(row)
        else:
            todo.append((seq, name))
    desc = "nothing to run"
    if todo:
        n = workers or min(len(todo), os.cpu_count() or 1)
        eng = RayEngine(address, workers, gpus_per_task) if engine == "ray" else LocalEngine(n)
        desc = eng.describe()
        try:
            pending = {}
            attempts: Dict[str, int] = {}
            for seq, name in todo:
                attempts[name] = 1
                pending[eng.submit(pipeline, seq, out, name, flags)] = (seq, name)
            while pending:
                done, _ = eng.wait_any(list(pending))
                for f in done:
                    seq, name = pending.pop(f)
                    try:
                        row = eng.result(f)
                    except Exception as e:  # the worker died (crash, OOM, lost node)
                        row = {
                            "name": name,
                            "sequence": seq,
                            "pipeline": pipeline,
                            "status": "failed",
                            "out": os.path.join(out, name),
                            "error": f"worker lost: {type(e).__name__}: {e}",
                        }
                    row["attempts"] = attempts[name]
                    if row["status"] == "failed" and attempts[name] <= retries:
                        print(
                            f"vigil.batch: {name}: attempt {attempts[name]} failed ({row.get('error')}); retrying",
                            file=sys.stderr,
                            flush=True,
                        )
                        attempts[name] += 1
                        pending[eng.submit(pipeline, seq, out, name, flags)] = (seq, name)
                        continue
                    rows[name] = row
                    prog.update(row)
        finally:
            eng.close()
    prog.close()
    ordered = [rows[n] for n in names]
    write_summary(out, ordered)
    wall = time.perf_counter() - t0
    count = lambda st: sum(1 for r in ordered if r["status"] == st)  # noqa: E731
    return {
        "rows": ordered,
        "done": count("done"),
        "failed": count("failed"),
        "skipped": count("skipped"),
        "wall_s": wall,
        "engine": desc,
    }


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m vigil.batch",
        description="Run a vigil pipeline over many sequences (one task per sequence).",
    )
    ap.add_argument("--engine", choices=("ray", "local"), default="local")
    ap.add_argument("--pipeline", choices=PIPELINES, required=True)
    ap.add_argument("--out", required=True, help="output root: OUT/<sequence name>/, OUT/summary.csv")
    ap.add_argument(
        "--address",
        help="Ray cluster to join (ray://HOST:10001 or HOST:6379 or 'auto'); default: start a local instance",
    )
    ap.add_argument("--workers", type=int, help="local: pool size; ray without --address: CPUs of the local instance")
    ap.add_argument("--retries", type=int, default=1, help="extra attempts for a failed sequence (default 1)")
    ap.add_argument(
        "--gpus-per-task",
        type=float,
        help="ray: GPUs per task (default 1 when the cluster has GPUs, else 0 = one CPU per task)",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a pipeline flag for every sequence, e.g. --set panel_every=0 (KEY alone = a switch)",
    )
    ap.add_argument("sequences", nargs="+", metavar="SEQ")
    a = ap.parse_args(argv)
    try:
        flags = parse_set(a.set)
        r = run_batch(
            a.engine,
            a.pipeline,
            a.out,
            a.sequences,
            address=a.address,
            workers=a.workers,
            retries=a.retries,
            flags=flags,
            gpus_per_task=a.gpus_per_task,
        )
    except ValueError as e:
        print(f"vigil.batch: error: {e}", file=sys.stderr)
        return 2
    for row in r["rows"]:
        if row["status"] == "failed":
            print(f"vigil.batch: failed: {row['name']} ({row['sequence']}): {row.get('error')}", file=sys.stderr)
    n = len(r["rows"])
    print(
        f"vigil.batch: {r['done']} done, {r['failed']} failed, {r['skipped']} skipped of {n} "
        f"in {r['wall_s']:.1f} s ({r['engine']}); summary: {os.path.join(os.path.abspath(a.out), 'summary.csv')}",
        flush=True,
    )
    return 1 if r["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
