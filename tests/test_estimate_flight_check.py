"""The single-run check a user can repeat: ``flexobs estimate`` on ``flight-vibration``, defaults.

``flexobs simulate flight-vibration`` (the scenario's seed, 3: 40 minutes at
2 kHz, every error of the navigation grade on) and ``flexobs estimate`` with no
configuration (the grade's default states, 51). Every estimated sensor
parameter must end within 3 of its own sigmas of the truth, and the RMS
attitude error about each navigation axis within a factor 2 of the mean
1-sigma the filter reports for it (either way: a filter whose sigmas are half or
twice its errors is not one to read observability from).

For an honest filter each of the 42 parameters ends beyond 3 sigma with
probability 0.27 %, one of them with about 11 %; one seed is one draw, which is
why the seed is fixed here and the statistical gate runs over many
(``tests/test_eskf_consistency.py``, ``make bench SUITES=consistency``).
Measured with this seed: the largest final error 2.39 sigma (``accel_bias_x``),
RMS attitude errors 4.17, 3.42 and 29.4 arcsec against mean sigmas of 3.96, 3.94
and 24.4 (ratios 1.05, 0.87, 1.21; the sigmas hold the 0.43 arcsec of gyro pulse
quantization).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexobs.experiments.cli import main
from flexobs.experiments.results import read_result

SEED = 3  # the scenario's own seed, stated so that the check names its draw


@pytest.mark.slow
def test_flight_vibration_defaults_parameters_within_3_sigma_attitude_sigmas_honest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data, result = tmp_path / "flight.h5", tmp_path / "result.h5"
    assert main(["simulate", "flight-vibration", "--seed", str(SEED), "-o", str(data)]) == 0
    capsys.readouterr()
    assert main(["estimate", str(data), "-o", str(result), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "ok", summary["reason"]
    assert len(summary["states"]) == 51
    params = summary["parameters"]
    assert len(params) == 42 and all("true" in p for p in params.values())
    z = {k: (p["value"] - p["true"]) / p["sigma"] for k, p in params.items()}
    assert all(abs(v) < 3.0 for v in z.values()), {k: v for k, v in z.items() if abs(v) >= 3}
    assert summary["metrics"]["parameter_errors_within_3_sigma"] == 42
    r = read_result(result)
    err = r.errors["nav"]["attitude"]  # (m, 3) rad, truth minus estimate, navigation axes
    sigma = r.nav["sigma"][:, 0:3]
    assert err.shape == sigma.shape
    ratio = np.sqrt(np.mean(err**2, axis=0)) / np.mean(sigma, axis=0)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
