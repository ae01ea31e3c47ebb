"""Python call overhead of vigil.stereo_disparity against the Rust call, 640x480, same
process, same context, interleaved repetitions (median of each).

    python python/bench/overhead.py [--reps 15]
"""

import argparse
import statistics
import time

import numpy as np

import vigil


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=15)
    a = ap.parse_args()
    rng = np.random.default_rng(3)
    h, w, shift = 480, 640, 12
    scene = rng.integers(0, 256, (h, w + shift), dtype=np.uint8)
    left = np.ascontiguousarray(scene[:, shift:])
    right = np.ascontiguousarray(scene[:, :w])
    g = vigil.default_gpu()
    vigil.stereo_disparity(left, right, gpu=g)  # warm-up: pipelines, buffers
    rust, py = [], []
    for _ in range(a.reps):
        rust += vigil._vigil._time_disparity(left, right, 1, gpu=g)
        t = time.perf_counter()
        d = vigil.stereo_disparity(left, right, gpu=g)
        py.append(time.perf_counter() - t)
    assert d.shape == (h, w)
    print(f"adapter: {g.info().get('adapter')} ({g.backend})")
    for what, f in (("median", statistics.median), ("min", min)):
        mr, mp = f(rust) * 1e3, f(py) * 1e3
        print(f"640x480 disparity, {a.reps} reps, {what}: rust {mr:.2f} ms, python {mp:.2f} ms, "
              f"overhead {mp - mr:+.2f} ms ({100 * (mp - mr) / mr:+.1f} %)")
    # the binding's own work, without the matcher: argument parsing (the CLI's parser),
    # copying the two images in and the float32 map out
    t = time.perf_counter()
    n = 200
    for _ in range(n):
        np.ascontiguousarray(left).copy(); np.ascontiguousarray(right).copy()
        np.empty((h, w), np.float32).copy()
    copies = (time.perf_counter() - t) / n * 1e3
    t = time.perf_counter()
    for _ in range(n):
        try:
            vigil.stereo_disparity(left, right[:, :1], gpu=g)  # refused after parsing + copying
        except ValueError:
            pass
    refused = (time.perf_counter() - t) / n * 1e3
    print(f"binding work alone: a call refused after parsing and copying its inputs "
          f"{refused:.3f} ms; numpy copies of the same bytes {copies:.3f} ms")


if __name__ == "__main__":
    main()
