"""Sequences per minute of `vigil.batch` on Ray (local instance) against --engine local,
same sequences, same number of workers.

    python python/bench/batch_throughput.py --vigil target/debug/vigil [--n 6] [--workers 2]
"""

import argparse
import os
import subprocess
import tempfile
import time

from vigil.batch import run_batch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vigil", default="target/debug/vigil")
    ap.add_argument("--n", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--pipeline", default="vista")
    a = ap.parse_args()
    d = tempfile.mkdtemp(prefix="vigil-batch-bench-")
    seqs = []
    for k in range(a.n):
        s = os.path.join(d, f"seq{k}")
        subprocess.run([a.vigil, "sim", "stereo", "--out", s, "--frames", str(a.frames), "--width", "320",
                        "--height", "240", "--seed", str(k + 1), "--clutter", "6"], check=True,
                       capture_output=True)
        seqs.append(s)
    flags = {"panel_every": 0}
    res = {}
    for engine in ("local", "ray"):
        if engine == "ray":
            import ray

            t = time.perf_counter()
            ray.init(num_cpus=a.workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                     log_to_driver=False)
            start = time.perf_counter() - t
        t = time.perf_counter()
        r = run_batch(engine, a.pipeline, os.path.join(d, f"out_{engine}"), seqs, workers=a.workers,
                      retries=0, flags=flags)
        wall = time.perf_counter() - t
        assert r["done"] == a.n, r
        per = sorted(x["seconds"] for x in r["rows"])
        res[engine] = wall
        extra = ""
        if engine == "ray":
            extra = (f"; ray.init {start:.1f} s not counted (counted: "
                     f"{60 * a.n / (wall + start):.1f} seq/min)")
        print(f"{engine}: {a.n} sequences in {wall:.1f} s = {60 * a.n / wall:.1f} seq/min; "
              f"task median {per[len(per) // 2]:.2f} s{extra}")
        if engine == "ray":
            ray.shutdown()
    print(f"ray/local throughput ratio: {res['local'] / res['ray']:.2f}")


if __name__ == "__main__":
    main()
