"""`python -m vigil.batch` on a local Ray instance (loopback only) and on the local
process pool: 4 small sequences (the bundled flight + 3 simulated ones) and one corrupt
sequence; the outputs must be the bytes of sequential CLI runs, the corrupt one reported
while the others finish, and a second run must skip what is complete."""

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ASSETS, assert_same_tree, cli

FLAGS = {"panel_every": 2}


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    d = tmp_path_factory.mktemp("seqs")
    seqs = [shutil.copytree(ASSETS / "vista/flight_sign", d / "flight_sign")]
    for k, obstacle in ((2, "pole"), (3, "sign"), (4, "none")):
        out = d / f"sim{k}"
        cli("sim", "stereo", "--out", out, "--frames", 3, "--width", 320, "--height", 240,
            "--seed", k, "--obstacle", obstacle, "--clutter", 6)
        seqs.append(out)
    bad = shutil.copytree(ASSETS / "vista/flight_sign", d / "corrupt")
    p = bad / "left/000001.png"
    p.write_bytes(p.read_bytes()[:200])  # truncated image
    return [Path(s) for s in seqs], bad


@pytest.fixture(scope="module")
def reference(sequences, tmp_path_factory):
    """Sequential CLI runs of the good sequences."""
    ref = tmp_path_factory.mktemp("ref")
    good, _ = sequences
    for s in good:
        cli("vista", "run", s, "--out", ref / s.name, "--panel-every", FLAGS["panel_every"])
    return ref


def _summary(out):
    with open(out / "summary.csv", newline="") as f:
        return {r["name"]: r for r in csv.DictReader(f)}


def _check(out, sequences, reference, retries):
    good, bad = sequences
    rows = _summary(out)
    assert sorted(rows) == sorted([s.name for s in good] + [bad.name])
    for s in good:
        assert rows[s.name]["status"] == "done", rows[s.name]
        assert_same_tree(reference / s.name, out / s.name)
    r = rows[bad.name]
    assert r["status"] == "failed"
    assert int(r["attempts"]) == retries + 1
    assert "000001.png" in r["error"] and "ValueError" in r["error"]


def test_ray_batch_matches_sequential_cli_and_reports_the_corrupt_sequence(sequences, reference, tmp_path):
    ray = pytest.importorskip("ray")
    from vigil.batch import run_batch

    good, bad = sequences
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
             log_to_driver=False)
    try:
        out = tmp_path / "out"
        r = run_batch("ray", "vista", str(out), [str(s) for s in good + [bad]], retries=1, flags=FLAGS)
        assert (r["done"], r["failed"], r["skipped"]) == (4, 1, 0)
        assert r["engine"].startswith("ray")
        _check(out, sequences, reference, retries=1)
        # resumed: complete outputs are skipped, the corrupt one is tried again
        r = run_batch("ray", "vista", str(out), [str(s) for s in good + [bad]], retries=0, flags=FLAGS)
        assert (r["done"], r["failed"], r["skipped"]) == (0, 1, 4)
        rows = _summary(out)
        assert rows["sim2"]["status"] == "skipped" and rows["sim2"]["frames"] == "3"
    finally:
        ray.shutdown()


def test_local_engine_and_resume_after_damage(sequences, reference, tmp_path):
    from vigil.batch import complete, run_batch

    good, bad = sequences
    out = tmp_path / "out"
    r = run_batch("local", "vista", str(out), [str(s) for s in good + [bad]], workers=2, retries=0, flags=FLAGS)
    assert (r["done"], r["failed"], r["skipped"]) == (4, 1, 0)
    _check(out, sequences, reference, retries=0)
    # a damaged output (a file removed) and a changed flag are not complete
    victim = sorted((out / "sim3").glob("fig7_*.png"))[0]
    victim.unlink()
    assert complete(str(out), "sim3", "vista", str(good[2]), FLAGS) is None
    assert complete(str(out), "sim4", "vista", str(good[3]), {"panel_every": 3}) is None
    assert complete(str(out), "sim4", "vista", str(good[3]), FLAGS) is not None
    r = run_batch("local", "vista", str(out), [str(s) for s in good], workers=2, retries=0, flags=FLAGS)
    assert (r["done"], r["failed"], r["skipped"]) == (1, 0, 3)
    assert_same_tree(reference / "sim3", out / "sim3")


def test_command_line_final_line_and_exit_status(sequences, tmp_path):
    good, bad = sequences
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "vigil.batch", "--engine", "local", "--pipeline", "vista",
           "--out", str(out), "--workers", "2", "--retries", "0", "--set", "panel_every=0",
           str(good[1]), str(bad)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 1, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("vigil.batch: 1 done, 1 failed, 0 skipped of 2 in "), last
    assert "[2/2]" in r.stderr and "failed: corrupt" in r.stderr
    r = subprocess.run(cmd[:-1], capture_output=True, text=True)  # the good one only: skipped
    assert r.returncode == 0, r.stderr
    assert "0 done, 0 failed, 1 skipped of 1" in r.stdout
    r = subprocess.run(cmd[:-2] + [str(tmp_path / "nope")], capture_output=True, text=True)
    assert r.returncode == 2 and "no such sequence" in r.stderr
