"""The Python API against the CLI's bytes: same inputs, same parameters, the CLI's output
files compared byte for byte with what the Python call returns or writes."""

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import vigil
from conftest import (
    ASSETS,
    assert_same_tree,
    cli,
    read_pfm,
    read_png,
    tree,
    write_pfm,
    write_pgm,
)


def test_info_and_one_shared_context():
    i = vigil.info()
    assert i["backend"] in ("gpu", "cpu")
    assert i["version"] == vigil.__version__
    g = vigil.default_gpu()
    assert g is vigil.default_gpu()  # reused, not reopened
    assert g.backend == i["backend"]
    if os.environ.get("VIGIL_REQUIRE_GPU") == "1":
        assert i["backend"] == "gpu"
        assert i["adapter"] in cli("info").stdout


def _py(code, **env):
    e = dict(os.environ)
    e.update(env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e)


def test_vigil_force_cpu_and_adapter_are_honoured():
    r = _py("import vigil; i = vigil.info(); print(i['backend'], '|', i.get('reason'))", VIGIL_FORCE_CPU="1")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "cpu | VIGIL_FORCE_CPU=1"
    r = _py(
        "import vigil\ntry:\n vigil.Gpu()\nexcept RuntimeError as e:\n print('RuntimeError:', e)",
        VIGIL_ADAPTER="no-such-adapter-xyz",
        VIGIL_REQUIRE_GPU="1",
    )
    assert r.returncode == 0, r.stderr
    c = cli("info", check=False, env={"VIGIL_ADAPTER": "no-such-adapter-xyz", "VIGIL_REQUIRE_GPU": "1"})
    assert c.returncode != 0
    msg = c.stderr.strip().splitlines()[-1].removeprefix("vigil: error: ")
    assert "no-such-adapter-xyz" in msg
    assert r.stdout.strip() == f"RuntimeError: {msg}"


def test_median_is_the_front_end_median():
    rng = np.random.default_rng(7)
    img = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    for k in (1, 3, 5, 7):
        got = vigil.median(img, k=k)
        r = k // 2
        p = np.pad(img, r, mode="edge")
        win = np.lib.stride_tricks.sliding_window_view(p, (k, k))
        want = np.median(win.reshape(img.shape + (k * k,)), axis=-1).astype(np.uint8)
        assert got.dtype == np.uint8 and got.shape == img.shape
        np.testing.assert_array_equal(got, want)


def test_stereo_disparity_matches_cli_bytes(tmp_path, aloe):
    left, right = aloe
    for kw, flags in [
        ({}, []),
        (
            dict(max_disp=32, block=7, lr_tol=-1, uniqueness=0, subpixel=False, min_disp=2),
            ["--max-disp", 32, "--block", 7, "--lr-tol", -1, "--uniqueness", 0, "--subpixel", "false", "--min-disp", 2],
        ),
    ]:
        out = tmp_path / f"d{len(flags)}.pfm"
        cli("stereo", "disparity", "--left", ASSETS / "stereo/aloe_left.png", "--right",
            ASSETS / "stereo/aloe_right.png", "--out", out, *flags)
        want, raw = read_pfm(out)
        got = vigil.stereo_disparity(left, right, **kw)
        assert got.dtype == np.float32 and got.shape == left.shape
        assert np.ascontiguousarray(got[::-1], "<f4").tobytes() == raw
        assert np.isinf(got).any() and np.isfinite(got).mean() > 0.5


def test_sonar_segment_matches_cli_bytes(tmp_path):
    # a bare image (no sidecar): pixel units, as `vigil sonar segment` treats it
    src = ASSETS / "sonar/b002_crop.png"
    bare = tmp_path / "b002.png"
    bare.write_bytes(src.read_bytes())
    cli("sonar", "segment", bare, "--out", tmp_path / "cli", "--median", 7, "--low", "98%",
        "--high", "99.7%", "--min-area", 6)
    img = read_png(src)
    cols = vigil.sonar_segment(img, median=7, low="98%", high="99.7%", min_area=6,
                               out=tmp_path / "py", name="b002")
    assert_same_tree(tmp_path / "cli", tmp_path / "py")
    lines = (tmp_path / "cli/b002.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert list(cols) == header
    rows = [l.split(",") for l in lines[1:]]
    assert len(rows) == len(cols["id"]) > 3
    for j, name in enumerate(header):
        printed = [r[j] for r in rows]
        for v, p in zip(cols[name], printed):
            decimals = len(p.split(".")[1]) if "." in p else 0
            if name == "truncated":
                assert int(bool(v)) == int(p)
            else:
                assert f"{float(v):.{decimals}f}" == p, (name, v, p)
    # absolute levels as ints, and the CLI's flags beyond the named ones
    c2 = vigil.sonar_segment(img, median=7, low=120, high=200, keep_border=True)
    cli("sonar", "segment", bare, "--out", tmp_path / "cli2", "--median", 7, "--low", 120,
        "--high", 200, "--keep-border")
    n = len((tmp_path / "cli2/b002.csv").read_text().splitlines()) - 1
    assert len(c2["id"]) == n


def test_fovea_matches_cli_bytes(tmp_path, aloe):
    left, right = aloe
    disp = vigil.stereo_disparity(left, right)
    write_pfm(tmp_path / "d.pfm", disp)
    for rings, wedges in ((64, 128), (24, 48)):
        out = tmp_path / f"seg{rings}"
        cli("stereo", "segment", "--left", ASSETS / "stereo/aloe_left.png", "--disp",
            tmp_path / "d.pfm", "--rings", rings, "--wedges", wedges, "--out", out)
        f = vigil.fovea(left, disp, rings=rings, wedges=wedges)
        assert f["intensity"].shape == (rings, wedges)
        np.testing.assert_array_equal(f["cortical"], read_png(out / "cortical.png"))
        np.testing.assert_array_equal(f["intensity_image"], read_png(out / "fovea_intensity.png"))
        np.testing.assert_array_equal(f["disparity_image"], read_png(out / "fovea_disparity.png"))
        assert np.isfinite(f["disparity"]).mean() > 0.5
    f = vigil.fovea(left)  # no disparity: every sector invalid
    assert np.isnan(f["disparity"]).all() and (f["valid"] == 0).all()


TIMING = re.compile(r"^(ms_|.*_ms$|hz$|out$)")


def _same_summary(py, path):
    import json

    want = json.loads(Path(path).read_text())
    assert sorted(py) == sorted(want)
    for k in want:
        if not TIMING.match(k):
            assert py[k] == want[k], k


def test_cml_run_matches_cli_bytes(tmp_path):
    seq = ASSETS / "sonar/sim_tank"
    cli("cml", "run", seq, "--out", tmp_path / "cli", "--json", tmp_path / "cli.json")
    s = vigil.cml_run(seq, tmp_path / "py")
    assert_same_tree(tmp_path / "cli", tmp_path / "py")
    _same_summary(s, tmp_path / "cli.json")
    assert s["frames"] == len(list(seq.glob("frame_*.toml"))) > 10 and s["command"] == "cml run"
    # flags as keyword arguments
    cli("cml", "run", seq, "--out", tmp_path / "cli2", "--associator", "gnn", "--p-d", 0.9,
        "--no-skew", "--sigma-acc", "0.002,0.002,0.001")
    vigil.cml_run(seq, tmp_path / "py2", associator="gnn", p_d=0.9, no_skew=True,
                  sigma_acc=(0.002, 0.002, 0.001))
    assert_same_tree(tmp_path / "cli2", tmp_path / "py2")


def test_cml_run_of_a_landmark_log_matches_cli_bytes(tmp_path):
    # A landmark log (no sequence folder) with the odometry bias states on, through the
    # config file as the CLI reads it.
    world = tmp_path / "world"
    cli("sim", "landmarks", "--out", world, "--seed", 4, "--steps", 600)
    cfg = tmp_path / "bias.toml"
    cfg.write_text("[tracker]\nodometry_bias = true\n")
    log = dict(observations=world / "observations.csv", odometry=world / "odometry.csv",
               truth=world / "truth.json", fov_range=30, fov_span=180, config=cfg)
    flags = []
    for k, v in log.items():
        flags += ["--" + k.replace("_", "-"), v]
    cli("cml", "run", "--out", tmp_path / "cli", "--json", tmp_path / "cli.json", *flags)
    s = vigil.cml_run(None, tmp_path / "py", **log)
    assert_same_tree(tmp_path / "cli", tmp_path / "py")
    _same_summary(s, tmp_path / "cli.json")
    assert s["frames"] > 100
    for k in ("odometry_scale_error", "odometry_scale_error_sigma", "gyro_bias", "gyro_bias_sigma"):
        assert k in s, k
    # a bias setting without the states is refused, naming the key
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker]\nodometry_scale_sigma = 0.02\n")
    with pytest.raises(ValueError, match="odometry_scale_sigma"):
        vigil.cml_run(None, tmp_path / "bad", **{**log, "config": bad})


def test_vista_run_matches_cli_bytes(tmp_path):
    seq = ASSETS / "vista/flight_sign"
    cli("vista", "run", seq, "--out", tmp_path / "cli", "--panel-every", 2, "--json", tmp_path / "cli.json")
    s = vigil.vista_run(seq, tmp_path / "py", panel_every=2)
    assert_same_tree(tmp_path / "cli", tmp_path / "py")
    _same_summary(s, tmp_path / "cli.json")


def _sidecar_time(p: Path) -> float:
    m = re.search(r"(?m)^time\s*=\s*([-+0-9.eE]+)", p.read_text())
    return float(m.group(1))


def test_streaming_cml_matches_cli_bytes(tmp_path):
    seq = ASSETS / "sonar/sim_tank"
    cli("cml", "run", seq, "--out", tmp_path / "cli", "--json", tmp_path / "cli.json")
    sidecars = sorted(seq.glob("frame_*.toml"))
    c = vigil.Cml({"sidecar": sidecars[0], "sequence": seq})
    assert c.map() is None
    for k, sc in enumerate(sidecars):
        rec = c.step(read_png(sc.with_suffix(".png")), _sidecar_time(sc))
        assert rec["frame"] == k and len(c) == k + 1
        assert len(rec["observations"]) == len(rec["labels"])
    m = c.map()
    assert m["frames"] == len(sidecars) and len(m["vehicle"]) == 6
    assert len(m["vehicle_cov"]) == 6 and all(len(t["cov"]) == 4 for t in m["targets"])
    s = c.finish(tmp_path / "py")
    assert_same_tree(tmp_path / "cli", tmp_path / "py")
    _same_summary(s, tmp_path / "cli.json")
    with pytest.raises(ValueError, match="finish"):
        c.step(read_png(sidecars[0].with_suffix(".png")), 1e6)


def test_streaming_cml_odometry_and_config_flags(tmp_path):
    seq = ASSETS / "sonar/sim_tank"
    sidecars = sorted(seq.glob("frame_*.toml"))
    a = vigil.Cml({"sidecar": sidecars[0], "sequence": seq, "associator": "gnn"})
    b = vigil.Cml({"sidecar": sidecars[0], "sequence": seq, "associator": "gnn"})
    for sc in sidecars[:6]:
        img, t = read_png(sc.with_suffix(".png")), _sidecar_time(sc)
        ra = a.step(img, t)
        rb = b.step(img, t, odometry=(0.05, 0.0, 0.0, 1e-6, 1e-6, 1e-7))
    # a confident odometry of 5 cm per frame forward pulls the estimate forward
    assert rb["x"] > ra["x"]
    assert a.finish()["associator"] == "gnn"
    with pytest.raises(ValueError, match="odometry"):
        b.step(img, t + 10, odometry=(1.0, 2.0))


# --------------------------------------------------------------------------------- errors


def test_errors_are_value_errors_with_the_cli_message(tmp_path, aloe):
    left, right = aloe
    with pytest.raises(ValueError, match="2-D uint8"):
        vigil.median(left.astype(np.float32))
    with pytest.raises(ValueError, match="2-D uint8"):
        vigil.median(np.zeros((2, 3, 4), np.uint8))
    # the CLI's message for the same bad parameter
    png = write_pgm(tmp_path / "f.pgm", left)
    r = cli("sonar", "segment", png, "--out", tmp_path / "o", "--median", 4, check=False)
    with pytest.raises(ValueError) as e:
        vigil.median(left, k=4)
    assert str(e.value) == _err(r)
    r = cli("sonar", "segment", png, "--out", tmp_path / "o", "--low", "abc", check=False)
    with pytest.raises(ValueError) as e:
        vigil.sonar_segment(left, low="abc")
    assert str(e.value) == _err(r)
    # sizes differ
    r = cli("stereo", "disparity", "--left", png, "--right",
            write_pgm(tmp_path / "r.pgm", right[:100]), "--out", tmp_path / "d.pfm", check=False)
    with pytest.raises(ValueError) as e:
        vigil.stereo_disparity(left, right[:100])
    assert str(e.value) == _err(r)
    # a missing sequence, a bad flag value, an unknown flag
    for kw, flags in [({}, []), ({"p_d": 2}, ["--p-d", 2]), ({"no_such_flag": 1}, ["--no-such-flag", 1])]:
        seq = tmp_path / "missing" if not kw else ASSETS / "sonar/sim_tank"
        r = cli("cml", "run", seq, "--out", tmp_path / "o2", *flags, check=False)
        assert r.returncode != 0
        with pytest.raises(ValueError) as e:
            vigil.cml_run(seq, tmp_path / "o3", **kw)
        assert str(e.value) == _err(r)
    with pytest.raises(ValueError, match="sidecar"):
        vigil.Cml({})


def _err(r) -> str:
    assert r.returncode != 0
    from conftest import cli_error

    return cli_error(r)


def test_a_run_the_cli_fails_raises_with_its_summary(tmp_path):
    seq = tmp_path / "flight"
    import shutil

    shutil.copytree(ASSETS / "vista/flight_sign", seq)
    (seq / "left/000002.png").write_bytes((seq / "left/000002.png").read_bytes()[:100])
    r = cli("vista", "run", seq, "--out", tmp_path / "cli", "--panel-every", 0, check=False)
    with pytest.raises(ValueError) as e:
        vigil.vista_run(seq, tmp_path / "py", panel_every=0)
    assert str(e.value) == _err(r)
    assert e.value.summary["skipped"] == [2]
    assert_same_tree(tmp_path / "cli", tmp_path / "py")


def test_gil_is_released_during_work(aloe):
    left, right = aloe
    big_l = np.tile(left, (2, 2))
    big_r = np.tile(right, (2, 2))
    vigil.stereo_disparity(big_l, big_r)  # warm up (pipelines, buffers)
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(1)
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t0 = time.perf_counter()
    t.start()
    for _ in range(3):
        vigil.stereo_disparity(big_l, big_r)
    dt = time.perf_counter() - t0
    stop.set()
    t.join()
    # the counting thread ran while the calls worked (with the GIL held it would get ~0
    # ticks: a sleep(1 ms) loop manages well over 10 per 100 ms when it can run)
    assert len(ticks) > 10 * dt / 0.1 * 0.3, (len(ticks), dt)


def test_docstring_examples_run():
    import doctest

    import vigil._vigil as native

    r = doctest.testmod(vigil)
    assert r.failed == 0 and r.attempted >= 20, r
    runner = doctest.DocTestRunner()
    for obj in (native.Gpu, native.Cml):
        for t in doctest.DocTestFinder().find(obj):
            runner.run(t)
    assert runner.failures == 0 and runner.tries >= 3, (runner.failures, runner.tries)
