"""Shared helpers: the repository, the `vigil` binary, a tiny PNG/PGM/PFM reader/writer
(numpy + zlib only, so the tests need nothing beyond numpy, pytest and ray)."""

import os
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
ASSETS = ROOT / "assets"


def vigil_bin() -> str:
    """VIGIL_BIN, else the binary `cargo test` / `cargo build` left in target/."""
    env = os.environ.get("VIGIL_BIN")
    if env:
        return env
    for prof in ("debug", "release"):
        p = ROOT / "target" / prof / "vigil"
        if p.exists():
            return str(p)
    pytest.skip("no vigil binary: run `cargo build` first or set VIGIL_BIN")


def cli(*args, check=True, env=None):
    """Runs the CLI; returns the CompletedProcess (text)."""
    e = dict(os.environ)
    e.update(env or {})
    r = subprocess.run(
        [vigil_bin(), *map(str, args)], capture_output=True, text=True, env=e, cwd=ROOT
    )
    if check and r.returncode != 0:
        raise AssertionError(f"vigil {' '.join(map(str, args))} failed ({r.returncode}):\n{r.stderr}")
    return r


def cli_error(r) -> str:
    """The message of the CLI's `vigil: error: ...` line (or clap's `error: ...`)."""
    for line in r.stderr.splitlines():
        for p in ("vigil: error: ", "error: "):
            if line.startswith(p):
                return line[len(p):]
    raise AssertionError(f"no error line in:\n{r.stderr}")


def read_png(path) -> np.ndarray:
    """8-bit gray or RGB(A), non-interlaced PNG → uint8 array."""
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    pos, idat, hdr = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, ctype, _, _, interlace = hdr
    assert depth == 8 and interlace == 0, (path, hdr)
    ch = {0: 1, 2: 3, 4: 2, 6: 4}[ctype]
    raw = zlib.decompress(idat)
    stride = w * ch
    out = np.zeros((h, stride), np.uint8)
    prev = np.zeros(stride, np.int32)
    for y in range(h):
        f = raw[y * (stride + 1)]
        line = np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1).astype(np.int32)
        cur = np.zeros(stride, np.int32)
        if f == 0:
            cur = line
        elif f == 2:
            cur = (line + prev) & 255
        else:
            for x in range(stride):
                a = cur[x - ch] if x >= ch else 0
                b = prev[x]
                c = prev[x - ch] if x >= ch else 0
                if f == 1:
                    v = a
                elif f == 3:
                    v = (a + b) // 2
                else:
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    v = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + v) & 255
        out[y] = cur
        prev = cur
    return out.reshape(h, w, ch)[:, :, 0] if ch == 1 else out.reshape(h, w, ch)


def write_pgm(path, img: np.ndarray) -> Path:
    h, w = img.shape
    Path(path).write_bytes(b"P5\n%d %d\n255\n" % (w, h) + np.ascontiguousarray(img, np.uint8).tobytes())
    return Path(path)


def read_pfm(path):
    """→ (header bytes, float32 array top-to-bottom, raw data bytes)."""
    data = Path(path).read_bytes()
    parts = data.split(b"\n", 3)
    assert parts[0] == b"Pf", parts[0]
    w, h = map(int, parts[1].split())
    scale = float(parts[2])
    raw = parts[3]
    dt = "<f4" if scale < 0 else ">f4"
    arr = np.frombuffer(raw, dt, w * h).reshape(h, w)[::-1]
    return arr.astype(np.float32), raw


def write_pfm(path, a: np.ndarray) -> Path:
    h, w = a.shape
    body = np.ascontiguousarray(a[::-1], "<f4").tobytes()
    Path(path).write_bytes(b"Pf\n%d %d\n-1\n" % (w, h) + body)
    return Path(path)


def tree(d) -> dict:
    """{relative path: bytes} of every file under d."""
    d = Path(d)
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


# Files whose columns named *_ms are wall-clock timings (`vigil vista run`'s frames.csv):
# no two runs agree there, CLI or not, so those columns are compared for shape only.
TIMED_CSV = {"frames.csv"}


def _without_timings(text: bytes) -> list:
    rows = [r.split(",") for r in text.decode().splitlines()]
    keep = [j for j, c in enumerate(rows[0]) if not c.endswith("_ms")]
    assert len(keep) < len(rows[0])  # the timing columns are where we expect them
    return [[r[j] for j in keep] + [len(r)] for r in rows]


def assert_same_tree(a, b):
    """Every file under a and b byte for byte (timing columns of TIMED_CSV excepted)."""
    ta, tb = tree(a), tree(b)
    assert sorted(ta) == sorted(tb), (sorted(ta), sorted(tb))
    assert ta, f"{a} is empty"
    for k in ta:
        if Path(k).name in TIMED_CSV:
            assert _without_timings(ta[k]) == _without_timings(tb[k]), f"{k} differs between {a} and {b}"
        else:
            assert ta[k] == tb[k], f"{k} differs between {a} and {b}"


@pytest.fixture
def aloe():
    return read_png(ASSETS / "stereo/aloe_left.png"), read_png(ASSETS / "stereo/aloe_right.png")


def copy_tree(src, dst) -> Path:
    shutil.copytree(src, dst)
    return Path(dst)
