#!/usr/bin/env python3
"""Same-run speed ratios of vigil against the CPU libraries users would pick instead.

Optional: needs numpy, opencv-python-headless, scipy, scikit-image and PyMaxflow
(``pip install numpy opencv-python-headless scipy scikit-image PyMaxflow``). It is never a
dependency of the crate or of its tests.

Usage::

    cargo build --release
    python3 benches/peers.py [--vigil target/release/vigil] [--baseline OTHER/vigil]
                             [--rounds 3] [--reps 15] [--json OUT]

Each round runs ``vigil bench --json`` once and then every peer, so vigil and the peers are
interleaved (vigil, peers, vigil, peers, ...) on the same machine state. The ratio reported
per stage is the median over rounds of (vigil ms / peer ms) — > 1 means vigil is slower.
With ``--baseline`` a second binary (say main's, built in another directory) runs in the
same rounds too (baseline, vigil, peers, ...; the two binaries swap places every other
round): the table has before/after columns, and the
front end's per-pass GPU times of both.
Peers run in memory with ``cv2.setNumThreads(2)``; vigil's rows include upload and
read-back where the stage has them (see README "Benchmarks").
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def need(mod):
    try:
        return __import__(mod)
    except ImportError:
        sys.exit(f"peers.py: Python module '{mod}' is missing (pip install {mod})")


np = need("numpy")
cv2 = need("cv2")
need("scipy")
from scipy import ndimage  # noqa: E402

cv2.setNumThreads(2)


def time_ms(reps, f):
    f()
    t = []
    for _ in range(max(1, reps)):
        s = time.perf_counter()
        f()
        t.append((time.perf_counter() - s) * 1e3)
    return statistics.median(t)


def sonar_frame(w, h, seed=1):
    """Speckle background plus bright discs, like vigil's bench frame (same size, similar
    component count; the content differs, which matters little to these stages)."""
    rng = np.random.default_rng(seed)
    img = rng.rayleigh(25.0, size=(h, w)).clip(0, 255).astype(np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    for _ in range(40):
        cx, cy, r = rng.integers(0, w), rng.integers(0, h), rng.integers(2, 9)
        m = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
        img[m] = np.minimum(img[m].astype(np.int32) + 150, 255).astype(np.uint8)
    return img


def stereo_pair(w, h, seed=1):
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.integers(0, 256, size=(h, w + 64)).astype(np.uint8), (3, 3), 0)
    left = tex[:, 32 : 32 + w].copy()
    right = tex[:, 26 : 26 + w].copy()  # 6 px disparity background
    return left, right


def peer_frontend(img):
    f = cv2.medianBlur(img, 5)
    hist = cv2.calcHist([f], [0], None, [256], [0, 256]).ravel()
    c = np.cumsum(hist) / hist.sum()
    low = int(np.searchsorted(c, 0.97))
    high = int(np.searchsorted(c, 0.99))
    n, lab, stats, cent = cv2.connectedComponentsWithStats(
        (f >= low).astype(np.uint8), connectivity=8
    )
    seeded = np.zeros(n, bool)
    seeded[np.unique(lab[f >= high])] = True
    seeded[0] = False
    return stats[seeded], cent[seeded]


def logpolar_labels(w, h, rings=64, wedges=128):
    cx, cy = w / 2.0, h / 2.0
    rmax = min(cx, cy)
    rho0 = max(1.0, wedges / (2 * np.pi))
    yy, xx = np.mgrid[0:h, 0:w]
    dx, dy = xx + 0.5 - cx, yy + 0.5 - cy
    r = np.hypot(dx, dy)
    th = (np.arctan2(dy, dx) % (2 * np.pi)) / (2 * np.pi)
    ring = np.where(
        r < rho0, 0, 1 + np.floor((rings - 1) * np.log(np.maximum(r, rho0) / rho0) / np.log(rmax / rho0))
    )
    wedge = np.floor(th * wedges) % wedges
    lab = (ring * wedges + wedge + 1).astype(np.int32)
    lab[r >= rmax] = 0
    return lab


def peers(reps):
    out = {}
    img = sonar_frame(640, 480)
    out["median5"] = time_ms(reps, lambda: cv2.medianBlur(img, 5))
    out["frontend"] = time_ms(reps, lambda: peer_frontend(img))
    left, right = stereo_pair(640, 480)
    for nd in (32, 64):
        bm = cv2.StereoBM_create(numDisparities=nd, blockSize=9)
        bm.setDisp12MaxDiff(1)
        bm.setUniquenessRatio(15)
        out[f"sad{nd}"] = time_ms(reps, lambda: bm.compute(left, right))
    lab = logpolar_labels(640, 480)
    idx = np.arange(1, 64 * 128 + 1)
    out["fovea"] = time_ms(reps, lambda: ndimage.median(img, lab, idx))
    try:
        import maxflow

        rng = np.random.default_rng(1)
        h, w = 64, 128
        right_w = rng.random((h, w))
        down_w = rng.random((h, w))
        src = rng.random((h, w))
        snk = rng.random((h, w))

        def solve():
            g = maxflow.Graph[float]()
            ids = g.add_grid_nodes((h, w))
            g.add_grid_edges(ids, weights=right_w, structure=np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0]]), symmetric=True)
            g.add_grid_edges(ids, weights=down_w, structure=np.array([[0, 0, 0], [0, 0, 0], [0, 1, 0]]), symmetric=True)
            g.add_grid_tedges(ids, src, snk)
            return g.maxflow()

        out["maxflow"] = time_ms(reps, solve)
    except ImportError:
        print("peers.py: PyMaxflow missing, max-flow row skipped", file=sys.stderr)
    return out


LAST_ROWS = []  # every row of the last `vigil bench --json` (pass-level breakdown)


def vigil_rows(binary, reps):
    r = subprocess.run([binary, "bench", "--json", "--reps", str(reps)], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"peers.py: '{binary} bench --json' failed ({r.returncode}): {r.stderr.strip()}")
    doc = json.loads(r.stdout)
    rows = doc["rows"]
    LAST_ROWS[:] = rows

    def pick(stage, size=None, params=None):
        for row in rows:
            if row["stage"] == stage and (size is None or row["size"] == size) and (
                params is None or params in row["params"]
            ):
                return row["ms"]
        return None

    return doc.get("adapter", "?"), {
        "median5": pick("sonar.median", params="k=5"),
        "frontend": pick("sonar.frontend"),
        "sad32": pick("stereo.sad", "640x480", "nd=32 "),
        "sad64": pick("stereo.sad", "640x480", "nd=64 "),
        "fovea": pick("stereo.logpolar", params="median"),
        "maxflow": pick("segment.bk"),
        "vista_k12": pick("vista.total", params="k=12 "),
        "partition_k16": pick("segment.partition", params="random grid"),
        "frontend_seq": pick("sonar.frontend.seq"),
        "sad32_seq": pick("stereo.sad.seq"),
        "vista_seq": pick("vista.total.seq"),
    }


LABELS = {
    "median5": ("median 5×5 (upload + read-back)", "cv2.medianBlur"),
    "frontend": ("sonar front end → blob list", "medianBlur + calcHist + connectedComponentsWithStats"),
    "sad32": ("SAD D=32, 9×9, L/R, uniq 15", "cv2.StereoBM disp12MaxDiff=1"),
    "sad64": ("SAD D=64", "cv2.StereoBM disp12MaxDiff=1"),
    "fovea": ("fovea 64×128 sector medians", "scipy.ndimage.median"),
    "maxflow": ("max-flow 64×128 grid", "PyMaxflow"),
}


PASS_PREFIX = "sonar."


def pass_rows():
    """The front end's per-pass GPU times (ms) of the last `vigil bench --json` (the rows
    whose params say "GPU timestamps", plus their sum)."""
    return {
        r["stage"][len(PASS_PREFIX):]: r["ms"]
        for r in LAST_ROWS
        if r["stage"].startswith(PASS_PREFIX)
        and ("GPU timestamps" in r.get("params", "") or r["stage"].endswith("passes_total"))
        and r.get("ms") is not None
    }


class Side:
    """The per-round samples of one vigil binary."""

    def __init__(self, binary):
        self.binary = binary
        self.ratios, self.vig, self.passes = {}, {}, {}
        self.adapter = "?"

    def sample(self, reps):
        self.adapter, v = vigil_rows(self.binary, reps)
        for name, ms in pass_rows().items():
            self.passes.setdefault(name, []).append(ms)
        return v

    def add(self, v, p):
        for key, ms in v.items():
            if ms is not None:
                self.vig.setdefault(key, []).append(ms)
            if ms is not None and key in p:
                self.ratios.setdefault(key, []).append(ms / p[key])


def med(v):
    return statistics.median(v) if v else None


def fmt(x, spec):
    return format(x, spec) if x is not None else " " * len(format(0.0, spec))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vigil", default=os.path.join("target", "release", "vigil"))
    ap.add_argument(
        "--baseline",
        help="a second vigil binary (e.g. main's) run in the same rounds: the table then has before/after columns",
    )
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--json", help="write the table as JSON to this file")
    a = ap.parse_args()
    for b in [a.vigil] + ([a.baseline] if a.baseline else []):
        if not os.path.exists(b):
            sys.exit(f"peers.py: no vigil binary at {b} (cargo build --release)")
    after = Side(a.vigil)
    before = Side(a.baseline) if a.baseline else None
    peer = {}
    for k in range(a.rounds):
        # Interleaved: (baseline,) vigil, peers in every round, on the same machine state;
        # the two binaries swap places every other round, so neither always runs second.
        if before and k % 2 == 1:
            va = after.sample(a.reps)
            vb = before.sample(a.reps)
        else:
            vb = before.sample(a.reps) if before else None
            va = after.sample(a.reps)
        p = peers(a.reps)
        if before:
            before.add(vb, p)
        after.add(va, p)
        for key, ms in p.items():
            peer.setdefault(key, []).append(ms)
        print(f"round {k + 1}/{a.rounds} done", file=sys.stderr)
    load = os.getloadavg()[0]
    sides = [("before", before), ("after", after)] if before else [("vigil", after)]
    print(f"adapter: {after.adapter}; rounds: {a.rounds}; reps: {a.reps}; load: {load:.2f}")
    if before:
        print(f"before: {before.binary}; after: {after.binary}")
    head = "".join(f" {n + ' ms':>10} {n[:1] + '/peer':>6}" for n, _ in sides)
    print(f"{'stage':<36}{head} {'peer ms':>9}  peer")
    table = []
    for key, (label, who) in LABELS.items():
        if key not in after.ratios:
            continue
        row = {"stage": label, "peer": who, "peer_ms": med(peer[key])}
        line = f"{label:<36}"
        for n, side in sides:
            ms, ratio = med(side.vig.get(key)), med(side.ratios.get(key))
            rr = side.ratios.get(key) or [0.0]
            row[f"{n}_ms"], row[f"{n}_ratio"] = ms, ratio
            row[f"{n}_ratio_range"] = [min(rr), max(rr)]
            line += f" {fmt(ms, '10.2f')} {fmt(ratio, '6.2f')}"
        table.append(row)
        print(f"{line} {row['peer_ms']:9.2f}  {who}")
    rows_ms = [
        ("vista_k12", "whole VISTA frame k=12 D=32"),
        ("partition_k16", "fast partition k=16 random grid"),
        ("frontend_seq", "throughput: sonar front end"),
        ("sad32_seq", "throughput: SAD D=32"),
        ("vista_seq", "throughput: whole VISTA frame k=12"),
    ]
    for key, label in rows_ms:
        if key not in after.vig:
            continue
        row, line = {"stage": label}, f"{label:<36}"
        for n, side in sides:
            ms = med(side.vig.get(key))
            row[f"{n}_ms"] = ms
            line += f" {fmt(ms, '10.2f')} {'':>6}"
        hz = 1e3 / row[f"{sides[-1][0]}_ms"]
        unit = "frames/s over the sequence" if key.endswith("_seq") else "Hz"
        table.append(row)
        print(f"{line} {'':>9}  ({hz:.1f} {unit})" if key in ("vista_k12",) or key.endswith("_seq") else line)
    names = list(dict.fromkeys([n for _, s in sides for n in s.passes]))
    if names:
        print("front-end GPU passes (ms, GPU timestamps, median of rounds):")
        for name in names:
            line = f"  {name:<34}"
            for n, side in sides:
                line += f" {fmt(med(side.passes.get(name)), '10.2f')} {'':>6}"
            print(line)
    if a.json:
        with open(a.json, "w") as f:
            passes = {n: {name: med(v) for name, v in s.passes.items()} for n, s in sides}
            json.dump(
                {
                    "adapter": after.adapter,
                    "load": load,
                    "rounds": a.rounds,
                    "rows": table,
                    "passes": passes,
                    "vigil_last_round": LAST_ROWS,
                },
                f,
                indent=2,
            )


if __name__ == "__main__":
    main()
