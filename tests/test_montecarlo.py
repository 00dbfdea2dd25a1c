"""``flexobs montecarlo``: reproducible on any number of workers or an external cluster,
resumable after a kill -9, and bad specifications end in one line with nothing written.

The campaign is tiny (6 s of ``shaker-sine-dwell`` at 500 Hz, three runs on two sweep
points, the six beta drawn per run, two estimators), so the figures come from the
machinery, not from the filter's convergence.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from flexobs.experiments.cli import main
from flexobs.experiments.montecarlo import load_campaign
from flexobs.experiments.montecarlo.run import draw_values, simulation_seed
from flexobs.experiments.reports.montecarlo import read_runs

SPEC = """
scenario = "shaker-sine-dwell"
duration_s = 6
runs = 3
seed = 11

[set]
"imu.rate_hz" = 500.0

[[draw]]
keys = ["imu.flexure_arcsec_per_g"]
distribution = "normal"
sigma = 1.0

[sweep]
"scenario.imu.gyro_arw_deg_per_sqrt_hr" = [0.001, 0.002]

[[estimator]]
name = "eskf"
method = "eskf"
set = { "filter.states" = ["beta"] }

[[estimator]]
name = "eskf-rts"
method = "eskf"
smooth = true
set = { "filter.epoch_interval_s" = 0.5, "filter.states" = ["beta"] }
"""

FLEXOBS = [sys.executable, "-m", "flexobs"]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "campaign.toml"
    path.write_text(SPEC, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def one_worker(spec: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("w1") / "campaign"
    assert main(["montecarlo", str(spec), "-o", str(out), "--workers", "1"]) == 0
    return out


@pytest.mark.slow
def test_outputs_of_a_campaign(one_worker: Path, spec: Path) -> None:
    rows = read_runs(one_worker / "runs.csv")
    # 2 sweep points x 3 runs x 2 estimators, in that order
    assert [(r["point"], r["run"], r["estimator"]) for r in rows] == [
        (p, r, e) for p in (0, 1) for r in range(3) for e in ("eskf", "eskf-rts")
    ]
    assert all(r["status"] == "ok" for r in rows)
    c = load_campaign(spec)
    for r in rows:
        # the seed and the drawn truth follow from the campaign seed, point and run alone
        assert r["seed"] == simulation_seed(11, r["point"], r["run"])
        drawn = draw_values(11, r["point"], r["run"], c.draws)
        assert r["beta_xy_true"] == pytest.approx(drawn["imu.flexure_arcsec_per_g.beta_xy"])
        assert r["scenario.imu.gyro_arw_deg_per_sqrt_hr"] == [0.001, 0.002][r["point"]]
        assert r["nees_states"] == 21 and r["nees_mean"] > 0
        assert r["nis_attitude_dof"] == 3 and r["nis_fixed_position_count"] == 60
    # the two estimators saw the same data set: the same truth in every run
    for a, b in zip(rows[::2], rows[1::2], strict=True):
        assert a["seed"] == b["seed"] and a["beta_zy_true"] == b["beta_zy_true"]
    # different runs and points draw different numbers
    assert len({r["beta_xy_true"] for r in rows}) == 6
    s = json.loads((one_worker / "summary.json").read_text())
    assert (s["runs"], s["completed"], s["failed"]) == (6, 6, 0)
    assert [(e["estimator"], e["point"]) for e in s["estimators"]] == [
        (e, p) for p in (0, 1) for e in ("eskf", "eskf-rts")
    ]
    e = s["estimators"][0]
    assert e["nees"]["epochs"] == 60 and len(e["nees"]["average"]) == 60
    assert e["nees"]["band"][0] < 21 < e["nees"]["band"][1]
    assert set(e["nis"]) == {"attitude", "fixed_position", "zero_velocity"}
    beta = e["parameters"]["beta_xy"]
    own = [r for r in rows if r["estimator"] == "eskf" and r["point"] == 0]
    err = np.array([r["beta_xy"] - r["beta_xy_true"] for r in own])
    assert beta["rmse"] == pytest.approx(float(np.sqrt(np.mean(err**2))))
    assert beta["crlb"] == pytest.approx(
        float(np.sqrt(np.mean([r["beta_xy_sigma"] ** 2 for r in own])))
    )
    html = (one_worker / "report.html").read_text()
    assert html.count("<img") == 5
    manifest = json.loads((one_worker / "manifest.json").read_text())
    assert [t["status"] for t in manifest["tasks"]] == ["ok"] * 6
    assert {t["seed"] for t in manifest["tasks"]} == {r["seed"] for r in rows}


def test_the_smoother_runs_beside_the_filter_on_the_same_data(tmp_path: Path) -> None:
    """ESKF + RTS and the GTSAM batch smoother solve one problem on each run's data.

    Both carry the same 21 states (the smoother carries beta of the optional blocks).

    They agree on beta within 0.2 of the smaller sigma (the bound of
    ``tests/test_smoother.py``, which holds the two to it on a longer run), and both
    report the NEES of the same 21 states.
    """
    spec = tmp_path / "both.toml"
    spec.write_text(
        SPEC.split("[sweep]")[0]
        + """
[[estimator]]
name = "eskf-rts"
method = "eskf"
smooth = true
set = { "filter.states" = ["beta"] }

[[estimator]]
name = "smoother"
method = "gtsam"
set = { "smoother.mode" = "batch", "filter.states" = ["beta"] }
""",
        encoding="utf-8",
    )
    out = tmp_path / "campaign"
    assert main(["montecarlo", str(spec), "-o", str(out), "--workers", "1", "--runs", "2"]) == 0
    rows = read_runs(out / "runs.csv")
    assert [(r["run"], r["estimator"]) for r in rows] == [
        (r, e) for r in range(2) for e in ("eskf-rts", "smoother")
    ]
    assert all(r["status"] == "ok" and r["nees_states"] == 21 for r in rows)
    for a, b in zip(rows[::2], rows[1::2], strict=True):
        assert a["seed"] == b["seed"]
        for c in ("xy", "xz", "yx", "yz", "zx", "zy"):
            sigma = min(a[f"beta_{c}_sigma"], b[f"beta_{c}_sigma"])
            assert abs(a[f"beta_{c}"] - b[f"beta_{c}"]) <= 0.2 * sigma
    # the NEES of the same times: the smoother's keyframes are the filter's epochs and one
    # at the start, which has no navigation-rate sample (the output starts a step later)
    for f in sorted((out / "runs").glob("*.json")):
        rows_of = json.loads(f.read_text())["record"]["rows"]
        series = {k: v["series"] for k, v in rows_of.items()}
        assert series["smoother"]["nees_t"] == series["eskf-rts"]["nees_t"]


@pytest.mark.slow
def test_two_workers_give_the_same_runs_csv(one_worker: Path, spec: Path, tmp_path: Path) -> None:
    out = tmp_path / "w2"
    assert main(["montecarlo", str(spec), "-o", str(out), "--workers", "2"]) == 0
    assert (out / "runs.csv").read_bytes() == (one_worker / "runs.csv").read_bytes()
    assert (out / "summary.json").read_bytes() == (one_worker / "summary.json").read_bytes()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@contextlib.contextmanager
def _dask_cluster(folder: Path, workers: int) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """A ``dask scheduler`` and ``dask worker`` processes on the loopback address."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).with_name("dask"))

    def start(*argv: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            [dask, *argv, "--no-dashboard"],
            cwd=folder,
            env=_env(),
            start_new_session=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    procs = [start("scheduler", "--host", "127.0.0.1", "--port", str(port))]
    try:
        procs.append(start("worker", address, "--nworkers", str(workers), "--nthreads", "1"))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(workers, timeout=120)
        yield address, procs[0]
    finally:
        for p in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture
def external_cluster(tmp_path: Path) -> Iterator[str]:
    with _dask_cluster(tmp_path, 2) as (address, _):
        yield address


@pytest.mark.slow
def test_an_external_cluster_gives_the_same_runs_csv(
    one_worker: Path, spec: Path, tmp_path: Path, external_cluster: str
) -> None:
    out = tmp_path / "ext"
    assert main(["montecarlo", str(spec), "-o", str(out), "--scheduler", external_cluster]) == 0
    assert (out / "runs.csv").read_bytes() == (one_worker / "runs.csv").read_bytes()


@pytest.mark.slow
def test_kill_minus_nine_then_resume(one_worker: Path, spec: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = [*FLEXOBS, "montecarlo", str(spec), "-o", str(out), "--workers", "1"]
    p = subprocess.Popen(
        cmd,
        env=_env(),
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    runs = out / "runs"
    try:
        _wait_for_a_run(p, runs)
    finally:
        # the command and its local cluster: scheduler, nanny and worker processes
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    kept = {f.name: f.stat().st_mtime_ns for f in runs.glob("*.json")}
    assert 1 <= len(kept) < 6, "the kill came too late to interrupt the campaign"
    assert not (out / "runs.csv").exists()
    # the folder holds a campaign: without --resume it is refused
    assert main(["montecarlo", str(spec), "-o", str(out), "--workers", "1"]) == 2
    assert main(["montecarlo", str(spec), "-o", str(out), "--workers", "2", "--resume"]) == 0
    # the runs committed before the kill were not run again
    assert {f: (runs / f).stat().st_mtime_ns for f in kept} == kept
    assert (out / "runs.csv").read_bytes() == (one_worker / "runs.csv").read_bytes()
    assert (out / "summary.json").read_bytes() == (one_worker / "summary.json").read_bytes()
    # a resume of a finished campaign runs nothing and writes the same files
    assert main(["montecarlo", str(spec), "-o", str(out), "--resume", "--workers", "1"]) == 0
    assert (out / "runs.csv").read_bytes() == (one_worker / "runs.csv").read_bytes()


def _wait_for_a_run(p: subprocess.Popen[bytes], runs: Path) -> None:
    while p.poll() is None and not (runs.is_dir() and any(runs.glob("*.json"))):
        time.sleep(0.02)


@pytest.mark.slow
def test_scheduler_killed_then_resume_elsewhere(
    one_worker: Path, spec: Path, tmp_path: Path
) -> None:
    out = tmp_path / "lost"
    with _dask_cluster(tmp_path, 1) as (address, scheduler):
        cmd = [*FLEXOBS, "montecarlo", str(spec), "-o", str(out), "--scheduler", address]
        p = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _wait_for_a_run(p, out / "runs")
        os.killpg(scheduler.pid, signal.SIGKILL)
        _, err = p.communicate(timeout=120)
    # the command reports the lost cluster in one line and says how to go on
    assert p.returncode == 2, err
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and "lost the cluster" in lines[0] and "--resume" in lines[0]
    assert 1 <= len(list((out / "runs").glob("*.json"))) < 6
    # finished on another cluster (local workers): the same numbers
    assert main(["montecarlo", str(spec), "-o", str(out), "--resume", "--workers", "2"]) == 0
    assert (out / "runs.csv").read_bytes() == (one_worker / "runs.csv").read_bytes()


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_the_campaign_goes_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "failing.toml"
    # 500 Hz over 300 Hz is no whole number of samples: that estimator fails on every run
    spec.write_text(
        SPEC.split("[[draw]]")[0].replace("runs = 3", "runs = 2")
        + '[[estimator]]\nname = "good"\nmethod = "eskf"\n'
        + '[[estimator]]\nname = "bad"\nmethod = "eskf"\nset = { "filter.nav_rate_hz" = 300.0 }\n',
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert main(["montecarlo", str(spec), "-o", str(out), "--workers", "1", "--json"]) == 1
    s = json.loads(capsys.readouterr().out)
    assert (s["runs"], s["completed"], s["failed"]) == (2, 0, 2)
    good, bad = s["estimators"]
    assert (good["completed"], good["failed"], bad["completed"], bad["failed"]) == (2, 0, 0, 2)
    rows = read_runs(out / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "failed"] * 2
    for run, r in enumerate(rows[1::2]):
        # the reason names the run's data set, never the worker's temporary folder
        assert r["reason"].startswith(f"p000-r{run:05d}.h5: filter.nav_rate_hz: IMU rate 500 Hz")
        assert r["beta_xy"] is None
    assert [f["reason"] for f in s["failures"]] == [f"bad: {r['reason']}" for r in rows[1::2]]


# --- bad specifications ---------------------------------------------------------------------


def _fails(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, *extra: str) -> str:
    spec = tmp_path / "bad.toml"
    spec.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    code = main(["montecarlo", str(spec), "-o", str(out), "--workers", "1", *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("flexobs: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert not out.exists(), "nothing may be written for a bad specification"
    return err


MINIMAL = """
scenario = "shaker-sine-dwell"
duration_s = 120
runs = 8
seed = 1

[[estimator]]
name = "eskf-rts"
method = "eskf"
smooth = true
"""


def test_the_smallest_spec_is_valid(tmp_path: Path) -> None:
    spec = tmp_path / "small.toml"
    spec.write_text(MINIMAL, encoding="utf-8")
    c = load_campaign(spec)
    assert (c.runs, c.seed, c.duration_s, len(c.points)) == (8, 1, 120.0, 1)
    assert [(e.name, e.method, e.options.smooth) for e in c.estimators] == [
        ("eskf-rts", "eskf", True)
    ]
    assert load_campaign(spec, runs=3, seed=9).runs == 3


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("colour = 1\n" + MINIMAL, "bad.toml: colour: unknown key"),
        (
            MINIMAL.replace("smooth = true", "smoth = true"),
            "bad.toml: estimator[0].smoth: unknown key",
        ),
        (MINIMAL.replace("runs = 8", "runs = 0"), "bad.toml: runs:"),
        (MINIMAL + "[sweep]\n", "bad.toml: sweep: empty sweep"),
        (
            MINIMAL + '[sweep]\n"scenario.imu.rate_hz" = []\n',
            "bad.toml: sweep.scenario.imu.rate_hz:",
        ),
        (
            MINIMAL + '[sweep]\n"scenario.imu.colour" = [1]\n',
            "bad.toml: sweep.scenario.imu.colour:",
        ),
        (MINIMAL + '[sweep]\n"estimator.other.smooth" = [true]\n', "sweep.estimator.other.smooth"),
        (
            MINIMAL.replace('method = "eskf"', 'method = "kalman"'),
            "bad.toml: estimator[0].method: unknown method 'kalman'; available: eskf, gtsam",
        ),
        (MINIMAL.replace("seed = 1", "seed = -1"), "bad.toml: seed:"),
        (MINIMAL.replace("duration_s = 120", "duration_s = 1e6"), "bad.toml: duration_s:"),
        (
            MINIMAL + '[[draw]]\nkeys = ["imu.flexure_arcsec_per_g"]\ndistribution = "normal"\n',
            "bad.toml: draw[0]: a normal draw needs sigma",
        ),
        (
            MINIMAL + '[[draw]]\nkeys = ["imu.nothing"]\ndistribution = "normal"\nsigma = 1.0\n',
            "bad.toml: draw[0].keys:",
        ),
        (MINIMAL + '[[estimator]]\nname = "eskf-rts"\nmethod = "eskf"\n', "named twice"),
        (MINIMAL + '[set]\n"imu.rate_hz" = -5\n', "bad.toml: set:"),
        (
            MINIMAL.replace("smooth = true", 'set = { "filter.nav_rate_hz" = -1 }'),
            "bad.toml: estimator[0].set.filter.nav_rate_hz:",
        ),
        (MINIMAL.replace('"shaker-sine-dwell"', '"no-such-scenario"'), "bad.toml: scenario:"),
    ],
)
def test_bad_specs_end_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, expected: str
) -> None:
    assert expected in _fails(tmp_path, capsys, text)


def test_zero_runs_on_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "--runs: must be at least 1" in _fails(tmp_path, capsys, MINIMAL, "--runs", "0")


def test_unreachable_scheduler(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(MINIMAL, encoding="utf-8")
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{_free_port()}"
    code = main(["montecarlo", str(spec), "-o", str(out), "--scheduler", address, "--timeout", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert f"--scheduler {address}: no scheduler answered within 1 s" in err
    assert not out.exists()
