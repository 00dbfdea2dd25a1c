"""The Python API through its public names (``docs/api.md``), and the examples of that page."""

from __future__ import annotations

import gc
import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import flexobs
from flexobs.errors import DataError
from flexobs.estimators.evaluation import truth_at
from flexobs.experiments.cli import main
from flexobs.experiments.commands import UsageError
from flexobs.experiments.results import read_result

DOCS = Path(__file__).resolve().parents[1] / "docs" / "api.md"

# the shaker scenario's stated flexure (datasets/scenarios/shaker-sine-dwell.toml), arcsec/g
SHAKER_BETA = {
    "beta_xy": 0.5,
    "beta_xz": -0.3,
    "beta_yx": 0.8,
    "beta_yz": 0.2,
    "beta_zx": -0.6,
    "beta_zy": 0.4,
}


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> flexobs.Dataset:
    path = tmp_path_factory.mktemp("api") / "lab.h5"
    return flexobs.simulate(
        "shaker-sine-dwell", seed=5, duration_s=70.0, overrides={"imu.rate_hz": 1000.0}, path=path
    )


@pytest.fixture(scope="module")
def result(data: flexobs.Dataset) -> flexobs.Result:
    return flexobs.estimate(data)


def test_import_flexobs_loads_nothing_heavy() -> None:
    code = "import json, sys, flexobs\nprint(json.dumps(sorted(sys.modules)))\n"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    top = {m.split(".")[0] for m in json.loads(proc.stdout)}
    assert not top & {"numpy", "scipy", "h5py", "pandas", "matplotlib", "pydantic", "numba"}
    assert not any(m.startswith("flexobs.") for m in json.loads(proc.stdout))


def test_every_public_name_resolves() -> None:
    for name in flexobs.__all__:
        assert getattr(flexobs, name) is not None
        assert name in dir(flexobs)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = flexobs.nope  # type: ignore[attr-defined]


def test_one_exception_type_for_user_mistakes() -> None:
    assert issubclass(DataError, flexobs.FlexobsError)
    assert issubclass(UsageError, flexobs.FlexobsError)
    assert issubclass(DataError, ValueError)  # what callers caught before


def test_scenarios_are_those_the_command_lists(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    listed = {}
    for line in capsys.readouterr().out.splitlines():
        name, _, rest = line.partition("  ")
        listed[name] = re.sub(r"^\s*[\d.]+ min\s+", "", rest)
    assert flexobs.scenarios() == listed
    assert "shaker-sine-dwell" in listed


def test_simulate_writes_the_scenario(data: flexobs.Dataset) -> None:
    assert data.path.is_file() and data.imu_count == 70_000
    assert data.info.seed == 5 and data.info.imu_rate_hz == 1000.0
    assert data.true_flexure == pytest.approx(SHAKER_BETA, rel=1e-12)
    again = flexobs.load(data.path)
    assert isinstance(again, flexobs.Dataset)
    assert again.imu_count == data.imu_count
    assert again.duration_s == pytest.approx(70.0, abs=1e-9)
    with again.open() as reader:
        assert reader.truth is not None and reader.truth.t[-1] == pytest.approx(70.0)


def test_simulate_same_seed_same_increments(data: flexobs.Dataset) -> None:
    mem = flexobs.simulate(
        "shaker-sine-dwell", seed=5, duration_s=2.0, overrides={"imu.rate_hz": 1000.0}
    )
    other = flexobs.simulate(
        "shaker-sine-dwell", seed=6, duration_s=2.0, overrides={"imu.rate_hz": 1000.0}
    )
    with mem.open() as a, data.open() as b, other.open() as c:
        x, y, z = a.read_imu(), b.read_imu(0, 2000), c.read_imu()
    np.testing.assert_array_equal(x.dtheta, y.dtheta)
    assert not np.array_equal(x.dtheta, z.dtheta)  # sensor noise from another seed
    folder = mem.path.parent
    kept = mem.save(folder.parent / f"{folder.name}-kept.h5")
    del mem
    gc.collect()
    assert not folder.exists()  # the temporary data set went with its object
    assert isinstance(flexobs.load(kept.path), flexobs.Dataset)
    kept.path.unlink()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"scenario": "no-such"}, "no built-in scenario 'no-such'"),
        ({"scenario": "missing.toml"}, "missing.toml: No such file"),
        ({"overrides": {"imu.rate": 100.0}}, "imu.rate: unknown key"),
        ({"overrides": {"imu.rate_hz": 1.0}}, "imu.rate_hz: "),
        ({"seed": -1}, "seed must not be negative"),
        ({"seed": 1.5}, "seed must be a whole number"),
        ({"duration_s": 1e6}, "duration_s: duration 1000000.0 s is outside"),
    ],
)
def test_simulate_mistakes_are_one_line_errors(kwargs: dict[str, Any], message: str) -> None:
    args = {"scenario": "shaker-sine-dwell", **kwargs}
    with pytest.raises(flexobs.FlexobsError) as exc:
        flexobs.simulate(**args)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_parameters_table(data: flexobs.Dataset, result: flexobs.Result) -> None:
    assert result.ok and result.method == "eskf" and not result.smoothed
    p = result.parameters
    assert list(p.columns) == ["value", "sigma", "truth", "unit"]
    beta = p.loc[list(SHAKER_BETA)]
    assert (beta.unit == "arcsec/g").all()
    assert beta.truth.to_dict() == pytest.approx(SHAKER_BETA, rel=1e-12)
    assert p.loc["gyro_bias_x", "unit"] == "deg/hr" and p.loc["accel_bias_z", "unit"] == "micro-g"
    # the table is the --json summary's, which the command prints
    for name, row in result.summary["parameters"].items():
        assert p.loc[name, "value"] == row["value"] and p.loc[name, "truth"] == row["true"]
    assert (p.sigma > 0).all()


def test_covariance_by_block(result: flexobs.Result) -> None:
    # the navigation grade's default blocks (docs/estimation.md, "Every error of the grade")
    assert result.blocks == [
        "attitude",
        "velocity",
        "position",
        "gyro_bias",
        "accel_bias",
        "gyro_bias_gm",
        "accel_bias_gm",
        "beta",
        "gyro_scale_factor",
        "gyro_misalignment",
        "accel_scale_factor",
        "accel_misalignment",
        "accel_g2_sensitivity",
        "accel_cross_coupling",
    ]
    p = result.parameters
    for block, names in (("beta", list(SHAKER_BETA)), ("gyro_bias", ["gyro_bias_x"])):
        P = result.covariance(block)
        assert P.shape == (6, 6) if block == "beta" else P.shape == (3, 3)
        np.testing.assert_allclose(P, P.T, rtol=0, atol=0)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        # the diagonal is the table's 1-sigma squared (filter result: both its last epoch)
        sig = np.sqrt(np.diag(P))[: len(names)]
        np.testing.assert_allclose(sig, p.loc[names, "sigma"].to_numpy(), rtol=1e-12)
    att = result.covariance("attitude")  # deg^2; the file's sigma is in rad
    np.testing.assert_allclose(
        np.radians(np.sqrt(np.diag(att))), result.file.epochs["sigma"][-1, 0:3], rtol=1e-12
    )
    with pytest.raises(flexobs.FlexobsError, match="no block 'gyro_g_sensitivity'"):
        result.covariance("gyro_g_sensitivity")


def test_navigation_and_errors_against_truth(data: flexobs.Dataset, result: flexobs.Result) -> None:
    nav = result.navigation()
    assert nav.t.shape == (7000,) and nav.position.shape == (7000, 3) and nav.q_nb.shape[1] == 4
    assert nav.sigma is not None and nav.sigma.shape == (7000, 9)
    err = result.errors()
    assert err is not None and err.t.size > 0
    with data.open() as reader:
        truth = reader.truth
    assert truth is not None
    # velocity error by hand: truth interpolated to the solution times minus the solution
    idx = np.searchsorted(nav.t, err.t)
    _, _, v_true, _ = truth_at(truth, err.t)
    np.testing.assert_allclose(err.velocity, v_true - nav.velocity[idx], atol=1e-9)
    assert np.max(np.abs(err.position)) < 0.1  # the surveyed fixture holds it to cm
    with pytest.raises(flexobs.FlexobsError, match="not smoothed"):
        result.navigation(smoothed=True)


def test_save_is_the_file_of_the_command(
    data: flexobs.Dataset, result: flexobs.Result, tmp_path: Path
) -> None:
    result.save(tmp_path / "api.h5")
    assert main(["estimate", str(data.path), "-o", str(tmp_path / "cli.h5")]) == 0
    a, b = read_result(tmp_path / "api.h5"), read_result(tmp_path / "cli.h5")
    assert a.attrs == b.attrs
    for k in a.nav:
        np.testing.assert_array_equal(a.nav[k], b.nav[k])
    for group, blocks in a.covariance.items():
        for k, v in blocks.items():
            np.testing.assert_array_equal(v, b.covariance[group][k])
    back = flexobs.load(tmp_path / "cli.h5")
    assert isinstance(back, flexobs.Result)
    assert back.parameters.equals(result.parameters)
    np.testing.assert_array_equal(back.covariance("beta"), result.covariance("beta"))
    assert json.dumps(back.summary, sort_keys=True) == json.dumps(result.summary, sort_keys=True)
    with pytest.raises(flexobs.FlexobsError, match="is a folder"):
        result.save(tmp_path)


def test_smoothed_result(data: flexobs.Dataset) -> None:
    r = flexobs.estimate(data.path, smooth=True, overrides={"filter.epoch_interval_s": 2.0})
    assert r.smoothed and r.file.attrs["config"]["filter"]["epoch_interval_s"] == 2.0
    nav = r.navigation()
    assert nav.sigma is None and nav.t.shape == r.file.epochs["t"].shape
    err = r.errors()
    assert err is not None and err.t.size == nav.t.size
    p = r.parameters
    np.testing.assert_allclose(p.sigma.to_numpy(), r.file.smoothed["sigma"][0, 9:] / _scale(r))  # type: ignore[index]


def _scale(r: flexobs.Result) -> np.ndarray:
    return np.asarray(r.file.attrs["state_scale"][9:])


def test_configuration_sources_agree(tmp_path: Path) -> None:
    toml = tmp_path / "c.toml"
    toml.write_text("[filter]\nstates = ['beta', 'gyro_scale_factor']\nepoch_interval_s = 0.5\n")
    from_file = flexobs.configuration(toml)
    from_map = flexobs.configuration(
        {"filter": {"states": ["beta", "gyro_scale_factor"]}},
        overrides={"filter.epoch_interval_s": 0.5},
    )
    from_obj = flexobs.configuration(
        flexobs.configuration(),
        {"filter.states": ["beta", "gyro_scale_factor"], "filter.epoch_interval_s": 0.5},
    )
    assert from_file == from_map == from_obj
    assert from_file.filter.states == ("beta", "gyro_scale_factor")
    with pytest.raises(flexobs.FlexobsError, match=r"c\.toml: filter\.bogus: unknown key"):
        flexobs.configuration(toml, {"filter.bogus": 1})


def test_estimate_mistakes_are_one_line_errors(data: flexobs.Dataset, tmp_path: Path) -> None:
    cases: list[tuple[dict[str, Any], str]] = [
        ({"data": tmp_path / "missing.h5"}, "missing.h5: no such file"),
        ({"method": "kalman"}, "unknown method 'kalman'"),
        ({"overrides": {"filter.nav_rate": 100.0}}, "filter.nav_rate: unknown key"),
        ({"config": {"filter": {"states": ["bogus"]}}}, "unknown state block 'bogus'"),
        ({"config": 3}, "config must be a TOML file, a mapping or an EskfConfig"),
        ({"overrides": {"filter.nav_rate_hz": 300.0}}, "filter.nav_rate_hz: IMU rate 1000 Hz"),
    ]
    for kwargs, message in cases:
        args = {"data": data, **kwargs}
        with pytest.raises(flexobs.FlexobsError) as exc:
            flexobs.estimate(**args)
        assert message in str(exc.value) and "\n" not in str(exc.value), (kwargs, exc.value)


def test_methods_are_what_the_tree_has(data: flexobs.Dataset) -> None:
    import importlib.util

    has_smoother = importlib.util.find_spec("flexobs.estimators.smoother") is not None
    assert flexobs.methods() == (["eskf", "gtsam"] if has_smoother else ["eskf"])
    if has_smoother:
        with pytest.raises(flexobs.FlexobsError, match="smooth applies to method 'eskf'"):
            flexobs.estimate(data, "gtsam", smooth=True)
    else:
        with pytest.raises(flexobs.FlexobsError, match="no GTSAM smoother"):
            flexobs.estimate(data, "gtsam")


def test_plots_are_figures(result: flexobs.Result) -> None:
    from matplotlib.figure import Figure

    fig = result.plot()
    assert isinstance(fig, Figure)
    titles = {ax.get_title() for sub in fig.subfigs for ax in sub.axes}
    assert any("beta" in t for t in titles), titles


def test_load_refuses_what_is_neither(tmp_path: Path) -> None:
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    for name in ("junk.h5", "missing.h5"):
        with pytest.raises(flexobs.FlexobsError, match=name):
            flexobs.load(tmp_path / name)


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


@pytest.mark.slow
def test_the_examples_of_docs_api_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocks = _python_blocks(DOCS.read_text(encoding="utf-8"))
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, Any] = {"__name__": "__docs__"}
    for k, block in enumerate(blocks):
        exec(compile(block, f"{DOCS.name}[python block {k}]", "exec"), namespace)
    assert (tmp_path / "lab-result.h5").is_file() and (tmp_path / "lab-result.png").is_file()
    assert {p.name for p in (tmp_path / "observability").iterdir()} == {
        "ratio_vs_time.png",
        "information_per_segment.png",
        "directions.png",
    }
    # the script of the last example: three seeds, both estimators, beta errors over sigma
    z = namespace["z"]
    assert list(z.index) == [(m, s) for s in (11, 12, 13) for m in ("eskf", "gtsam")]
    assert list(z.columns) == list(SHAKER_BETA)
    # no y or z dwell in 70 s: beta_yx and beta_yz keep their prior (mean 0, sigma 1 arcsec/g)
    for name in ("beta_yx", "beta_yz"):
        np.testing.assert_allclose(z[name], -SHAKER_BETA[name], atol=0.02)


def test_progress_callable_counts_every_sample() -> None:
    done: list[int] = []
    data = flexobs.simulate(
        "paper-system-sinusoidal",
        duration_s=0.5,
        overrides={"imu.rate_hz": 1200.0},
        progress=done.append,
    )
    assert sum(done) == data.imu_count == 600


def test_dataset_quicklook_is_a_figure(data: flexobs.Dataset) -> None:
    from matplotlib.figure import Figure

    fig = data.plot()
    assert isinstance(fig, Figure) and "shaker-sine-dwell" in fig.get_suptitle()


def test_a_result_file_without_covariance(result: flexobs.Result, tmp_path: Path) -> None:
    from dataclasses import replace

    from flexobs.experiments.results import write_result

    write_result(tmp_path / "old.h5", replace(result.file, covariance={}))
    old = flexobs.load(tmp_path / "old.h5")
    assert isinstance(old, flexobs.Result) and old.parameters.equals(result.parameters)
    with pytest.raises(flexobs.FlexobsError, match="holds no covariance"):
        old.covariance("beta")


CAMPAIGN = """
scenario = "shaker-sine-dwell"
duration_s = 6
runs = 2
seed = 11

[set]
"imu.rate_hz" = 500.0

[[draw]]
keys = ["imu.flexure_arcsec_per_g"]
distribution = "normal"
sigma = 1.0

[[estimator]]
name = "eskf"
method = "eskf"
"""


@pytest.mark.slow
def test_montecarlo_is_the_campaign_of_the_command(tmp_path: Path) -> None:
    spec = tmp_path / "campaign.toml"
    spec.write_text(CAMPAIGN, encoding="utf-8")
    runs = flexobs.montecarlo(spec, tmp_path / "api", workers=1, report=False)
    assert main(["montecarlo", str(spec), "-o", str(tmp_path / "cli"), "--workers", "1"]) == 0
    assert (tmp_path / "api" / "runs.csv").read_bytes() == (
        tmp_path / "cli" / "runs.csv"
    ).read_bytes()
    assert len(runs) == 2 and list(runs["run"]) == [0, 1]
    assert (runs["status"] == "ok").all() and (runs["reason"] == "").all()
    assert runs["seed"].nunique() == 2  # each run its own spawned seed
    assert runs.attrs["summary"]["completed"] == 2 and runs.attrs["summary"]["failed"] == 0
    c = flexobs.campaign(tmp_path / "api")
    assert c.runs.equals(runs)
    assert c.summary == json.loads((tmp_path / "api" / "summary.json").read_text())
    assert list(c.estimators.estimator) == ["eskf"]
    assert bool(c.estimators.consistent[0]) == c.summary["estimators"][0]["consistent"]
    beta = c.parameters("eskf").loc["beta_xy"]
    errors = runs["beta_xy_error"] if "beta_xy_error" in runs else None
    if errors is not None:  # the RMSE is that of the errors in runs.csv
        assert beta["rmse"] == pytest.approx(float(np.sqrt(np.mean(errors**2))), rel=1e-9)
    assert list(c.figures()) == ["beta_errors", "nees", "nis", "rmse_crlb", "drift"]
    with pytest.raises(flexobs.FlexobsError, match="no estimator 'plain'"):
        c.parameters("plain")
    with pytest.raises(flexobs.FlexobsError, match="not a finished campaign folder"):
        flexobs.campaign(tmp_path)
    for mistake, message in (
        (lambda: flexobs.montecarlo(tmp_path / "none.toml", tmp_path / "x"), "none.toml"),
        (lambda: flexobs.montecarlo(spec, tmp_path / "x", workers=0), "workers must be"),
        (lambda: flexobs.montecarlo(spec, tmp_path / "api", workers=1), "api"),  # not resume
    ):
        with pytest.raises(flexobs.FlexobsError, match=message):
            mistake()


@pytest.mark.slow
def test_batch_records_a_failure_and_estimates_the_rest(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    good = flexobs.simulate(
        "shaker-sine-dwell", duration_s=8.0, overrides={"imu.rate_hz": 500.0}, path=logs / "good.h5"
    )
    raw = good.path.read_bytes()
    (logs / "truncated.h5").write_bytes(raw[: len(raw) // 2])
    table = flexobs.batch(logs, tmp_path / "out", workers=1)
    assert [Path(f).name for f in table["file"]] == ["good.h5", "truncated.h5"]
    assert list(table["status"]) == ["ok", "failed"]
    assert table["reason"][0] == "" and "truncated.h5" in table["reason"][1]
    summary = table.attrs["summary"]
    assert (summary["files"], summary["ok"], summary["failed"]) == (2, 1, 1)
    # the batch engine's estimate is the one of flexobs.estimate on the same file
    one = flexobs.estimate(good).parameters
    for name in ("beta_xy", "gyro_bias_x", "accel_bias_z"):
        assert table[name][0] == pytest.approx(one.loc[name, "value"], rel=1e-9, abs=1e-12)
        assert table[f"{name}_sigma"][0] == pytest.approx(one.loc[name, "sigma"], rel=1e-9)
    with pytest.raises(flexobs.FlexobsError, match="no such file or folder"):
        flexobs.batch([tmp_path / "nothing"], tmp_path / "out2", workers=1)


# --- observability, files, scenarios, imported logs, the paper ------------------------------


def test_observability_tables_are_the_command_report(
    result: flexobs.Result, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    obs = flexobs.observability(result)
    c = obs.coefficients
    assert list(c.index) == list(SHAKER_BETA)
    assert list(c.columns) == ["prior_sigma", "posterior_sigma", "ratio", "class", "unit"]
    # by hand from the posterior covariance of the result and the 1 arcsec/g prior
    P = result.covariance("beta")
    np.testing.assert_allclose(c.posterior_sigma, np.sqrt(np.diag(P)), rtol=1e-9)
    np.testing.assert_allclose(c.prior_sigma, 1.0, rtol=1e-12)
    np.testing.assert_allclose(c.ratio, c.posterior_sigma / c.prior_sigma, rtol=1e-12)
    expected = np.where(
        c.ratio <= 0.3, "observable", np.where(c.ratio <= 0.9, "weak", "unobservable")
    )
    assert list(c["class"]) == list(expected)
    # 60 s of rest, then 10 s of the x dwell in phase: the x coefficients begin to be learned
    assert c.loc["beta_xy", "ratio"] < 0.9 and c.loc["beta_yx", "ratio"] > 0.99
    # the correlation with the gyro biases, from the cross-covariance of the two blocks
    sb = np.sqrt(np.diag(P))
    sg = np.sqrt(np.diag(result.covariance("gyro_bias")))
    corr = result.covariance("beta", "gyro_bias") / np.outer(sb, sg)
    np.testing.assert_allclose(obs.bias_correlation.to_numpy(), corr, atol=1e-9)
    d = obs.directions
    W = d[list(SHAKER_BETA)].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(W, axis=1), 1.0, atol=0.02)  # weights rounded
    assert list(d.ratio) == sorted(d.ratio)
    assert list(obs.segments.index) == list(result.file.attrs["dataset"]["phases"])
    assert 0.0 <= obs.segments.to_numpy().min() and obs.segments.to_numpy().max() <= 1.0
    # the same report as the command's
    result.save(tmp_path / "r.h5")
    assert main(["observability", str(tmp_path / "r.h5"), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    again = flexobs.observability(tmp_path / "r.h5")
    assert json.dumps(again.report, sort_keys=True) == json.dumps(printed, sort_keys=True)
    assert str(again).startswith(f"{tmp_path / 'r.h5'}: observability")
    figures = obs.figures()
    assert list(figures) == ["ratio_vs_time", "information_per_segment", "directions"]
    written = obs.save_figures(tmp_path / "fig")
    assert [p.name for p in written] == [f"{n}.png" for n in figures]
    assert all(p.stat().st_size > 0 for p in written)
    with pytest.raises(flexobs.FlexobsError, match="segments must be"):
        flexobs.observability(result, segments=0)


def test_observability_refuses_a_data_set(data: flexobs.Dataset) -> None:
    with pytest.raises(flexobs.FlexobsError, match="not a flexobs estimation result"):
        flexobs.observability(data.path)


def test_export_csv_is_the_file_of_the_command(result: flexobs.Result, tmp_path: Path) -> None:
    rows = result.export_csv(tmp_path / "api.csv")
    result.save(tmp_path / "r.h5")
    assert main(["export", str(tmp_path / "r.h5"), "--csv", str(tmp_path / "cli.csv")]) == 0
    text = (tmp_path / "api.csv").read_text()
    assert text == (tmp_path / "cli.csv").read_text()
    lines = text.splitlines()
    assert rows == len(lines) - 1 == result.navigation().t.size
    header = lines[0].split(",")
    assert header[:4] == ["t_s", "latitude_deg", "longitude_deg", "altitude_m"]
    first = np.array(lines[1].split(","), dtype=float)
    nav = result.navigation()
    assert first[0] == pytest.approx(nav.t[0], abs=1e-6)
    assert first[1] == pytest.approx(np.degrees(nav.position[0, 0]), abs=1e-10)
    with pytest.raises(flexobs.FlexobsError, match="no smoothed solution"):
        result.export_csv(tmp_path / "s.csv", smoothed=True)


def test_dataset_summary_is_what_info_prints(
    data: flexobs.Dataset, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["info", str(data.path), "--json"]) == 0
    assert data.summary() == json.loads(capsys.readouterr().out)
    assert main(["info", str(data.path)]) == 0
    assert data.describe() == capsys.readouterr().out.rstrip("\n")
    s = data.summary()
    assert s["imu"]["samples"] == 70_000 and s["flexure_arcsec_per_g"] == pytest.approx(
        SHAKER_BETA, rel=1e-12
    )


def test_plots_write_png(data: flexobs.Dataset, result: flexobs.Result, tmp_path: Path) -> None:
    for item, name in ((data, "d.png"), (result, "r.png")):
        fig = item.plot(tmp_path / name, dpi=30)
        head = (tmp_path / name).read_bytes()[:8]
        assert head == b"\x89PNG\r\n\x1a\n"
        w, _ = fig.get_size_inches()
        png = (tmp_path / name).read_bytes()
        width = int.from_bytes(png[16:20], "big")
        assert width == pytest.approx(w * 30, abs=2)  # at the dpi asked


def test_scenario_is_what_the_command_shows(capsys: pytest.CaptureFixture[str]) -> None:
    s = flexobs.scenario("shaker-sine-dwell")
    assert main(["scenarios", "--show", "shaker-sine-dwell"]) == 0
    assert s.toml == capsys.readouterr().out
    assert s.name == "shaker-sine-dwell" and s.description == flexobs.scenarios()[s.name]
    # the mission's segments, summed from the TOML independently of the loader
    import tomllib

    segments = tomllib.loads(s.toml)["mission"]["segment"]
    assert s.duration_s == pytest.approx(sum(seg["duration_s"] for seg in segments))
    with pytest.raises(flexobs.FlexobsError, match="no built-in scenario 'nope'"):
        flexobs.scenario("nope")


def _static_imu_csv(path: Path, rate: float, seconds: float, accel_scale: float) -> Path:
    """An IMU at rest, level, rates and specific force (``accel_scale`` per m/s^2)."""
    n = int(rate * seconds)
    t = np.arange(1, n + 1) / rate
    g = 9.80665
    rows = [f"{tk:.6f},0,0,7.29e-5,0,0,{-g * accel_scale:.8f}" for tk in t]
    path.write_text("t,wx,wy,wz,ax,ay,az\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_import_log_is_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    imu = _static_imu_csv(tmp_path / "imu.csv", 100.0, 10.0, 1.0)
    data = flexobs.import_log(imu, tmp_path / "api.h5", gravity=9.80665, imu_grade="tactical")
    assert isinstance(data, flexobs.Dataset) and data.imu_count == 1000
    assert data.warnings == ()
    assert data.info.frame == "flat" and data.info.sensor_model.grade == "tactical"
    assert main(["import", str(imu), "-o", str(tmp_path / "cli.h5"), "--gravity", "9.80665",
                 "--imu-grade", "tactical"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert out == data.import_summary.replace("api.h5", "cli.h5") + "\n"
    assert "1000 IMU samples (rates), 10.0 s at 100.0 Hz" in out
    with data.open() as a, flexobs.load(tmp_path / "cli.h5").open() as b:  # type: ignore[union-attr]
        np.testing.assert_array_equal(a.read_imu().dtheta, b.read_imu().dtheta)
    # specific force in g given as m/s^2: imported, with the warning the command prints
    in_g = _static_imu_csv(tmp_path / "g.csv", 100.0, 10.0, 1.0 / 9.80665)
    warned = flexobs.import_log(in_g, tmp_path / "g.h5", gravity=9.80665)
    assert len(warned.warnings) == 1 and "looks like g" in warned.warnings[0]
    for kwargs, message in (
        ({"gyro_units": "deg/s"}, "unknown import option 'gyro_units'"),
        ({"body_frame": "xyz"}, "body_frame must be"),
        ({"initial": {"heading": (0, 0, 0)}}, "initial: unknown key 'heading'"),
    ):
        with pytest.raises(flexobs.FlexobsError, match=message):
            flexobs.import_log(imu, tmp_path / "x.h5", **kwargs)
    assert not (tmp_path / "x.h5").exists()
    assert set(flexobs.import_options()) >= {"gyro_unit", "gravity", "imu_grade", "lever_arm_b"}


def test_paper_is_the_table_of_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    from _paper_figures import DOCUMENTED

    fast = {"samples_per_period": 48, "periods": 60}
    p = flexobs.paper(**fast)
    t = p.table
    assert list(t.index) == list(DOCUMENTED)
    for case, (axis, printed, formula) in DOCUMENTED.items():
        assert t.loc[case, "axis"] == axis and t.loc[case, "paper_deg_per_hr"] == printed
        assert t.loc[case, "formula_deg_per_hr"] == pytest.approx(formula, rel=1e-4)
        assert t.loc[case, "simulated_deg_per_hr"] == pytest.approx(formula, rel=0.01)
        assert t.loc[case, f"formula_{axis}"] == t.loc[case, "formula_deg_per_hr"]
    assert main(["paper", "--json", "--samples-per-period", "48", "--periods", "60"]) == 0
    assert json.loads(capsys.readouterr().out) == p.to_json()
    # a changed input: no paper figure; eq. (28) is linear in the flexure angle gamma = beta a
    # (twice the angle, twice the drift), whatever acceleration gives it
    for change, factor in (({"gamma_arcsec": 100.0}, 2.0), ({"accel_g": 20.0}, 1.0)):
        row = flexobs.paper(
            "system-level-constant", inputs={"system-level-constant": change}, **fast
        ).table.loc["system-level-constant"]
        assert np.isnan(row.paper_deg_per_hr)
        assert row.formula_deg_per_hr == pytest.approx(factor * 0.0012120, rel=1e-4)
        assert row.simulated_deg_per_hr == pytest.approx(factor * 0.0012120, rel=0.01)
    for kwargs, message in (
        ({"cases": "nope"}, "unknown paper case 'nope'"),
        ({"inputs": {"system-level-constant": {"accel_g": -1.0}}}, "system-level-constant.accel_g"),
        ({"inputs": {"sensor-level": {"bogus": 1.0}}}, "sensor-level.bogus: unknown input"),
        ({"samples_per_period": 50}, "multiple of 4"),
    ):
        with pytest.raises(flexobs.FlexobsError, match=message):
            flexobs.paper(**kwargs)  # type: ignore[arg-type]
    known = flexobs.paper_inputs()
    assert known["system-level-constant"]["inputs"]["accel_axis"]["choices"] == ["x", "y", "z"]
    assert known["simulation"] == {"samples_per_period": 80, "periods": 200}


def test_paper_figures_are_those_of_the_report() -> None:
    figs = flexobs.paper(samples_per_period=48, periods=60).figures(points=4)
    assert list(figs) == [
        "drift_vs_time",
        "drift_vs_phase",
        "drift_vs_frequency",
        "small_angle_validity",
    ]


def test_demo_refuses_a_bad_duration(tmp_path: Path) -> None:
    # the reports themselves: tests/test_report.py runs `flexobs demo`, written on flexobs.demo
    with pytest.raises(flexobs.FlexobsError, match="duration_s must be positive"):
        flexobs.demo(tmp_path, duration_s=0.0)
    assert not any(tmp_path.iterdir())
