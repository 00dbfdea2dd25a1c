"""The paper's three cases: closed form and exact simulation agree; the paper's slips."""

from __future__ import annotations

import numpy as np
import pytest

from flexobs.experiments.studies import paper


@pytest.fixture(scope="module")
def rows() -> dict[str, paper.CaseResult]:
    return {r.case: r for r in (paper.evaluate(cls()) for cls in paper.CASES)}


def test_closed_form_and_simulation_agree_within_one_percent(
    rows: dict[str, paper.CaseResult],
) -> None:
    for r in rows.values():
        assert r.simulated_deg_per_hr == pytest.approx(r.formula_deg_per_hr, rel=0.01), r.case
        # the other axes agree too, to 1% of the reported one
        diff = np.abs(np.subtract(r.simulated_vector, r.formula_vector))
        assert diff.max() < 0.01 * abs(r.formula_deg_per_hr)


def test_values_and_flags(rows: dict[str, paper.CaseResult]) -> None:
    sensor = rows["sensor-level"]
    # (alpha nu eps / 2) gamma, see test_closed_forms.test_eq20_by_hand
    assert sensor.formula_deg_per_hr == pytest.approx(0.003828, abs=1e-6)
    assert sensor.flagged and sensor.paper_deg_per_hr == 0.002
    const = rows["system-level-constant"]
    assert const.formula_deg_per_hr == pytest.approx(5 * 50 / 206264.806, rel=1e-6)
    assert not const.flagged and "20 arcsec" in const.note
    sinus = rows["system-level-sinusoidal"]
    assert sinus.formula_deg_per_hr == pytest.approx(-0.05483, abs=1e-5)
    assert not sinus.flagged and "magnitude" in sinus.note


def test_sign_of_the_sensor_level_drift_from_simulation(rows: dict[str, paper.CaseResult]) -> None:
    """The exact simulation settles eq. (20)'s sign: positive for a bend toward x at tau0 = 0."""
    assert rows["sensor-level"].simulated_deg_per_hr > 0


def test_changed_inputs_drop_the_papers_figure() -> None:
    case = paper.with_inputs(paper.ConstantAccelerationCase(), accel_axis="x")
    r = paper.evaluate(case)
    assert r.paper_deg_per_hr is None and "non-commutativity adds" in r.note
    assert r.simulated_deg_per_hr == pytest.approx(r.formula_deg_per_hr, rel=0.01)


@pytest.mark.parametrize(
    ("case", "field", "value", "match"),
    [
        (paper.SinusoidalAccelerationCase(), "accel_g", -1.0, "outside"),
        (paper.SinusoidalAccelerationCase(), "vibration_hz", 0.0, "positive"),
        (paper.SensorLevelCase(), "dither_amplitude_deg", float("nan"), "finite"),
        (paper.ConstantAccelerationCase(), "accel_axis", "w", "accel_axis"),
        (
            paper.ConstantAccelerationCase(coning_hz=0.1),
            "coning_drift_deg_per_hr",
            1e5,
            "cone angle",
        ),
    ],
)
def test_inputs_are_validated(case: paper.PaperCase, field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        paper.with_inputs(case, **{field: value})


def test_where_the_small_angle_forms_stop_holding() -> None:
    """Sweeps into large amplitudes: eq. (30) and eq. (20) fall behind exact kinematics.

    At 100 arcsec both hold to 1e-4; eq. (30) is off by more than 1% at a 10 deg cone,
    eq. (20) by more than 5% at a 45 deg dither, where the Bessel form still holds.
    """
    sinus = paper.sweep(paper.SinusoidalAccelerationCase(), "cone_arcsec", [100.0, 36000.0])
    rel = sinus.simulated / sinus.formula - 1
    assert abs(rel[0]) < 1e-4 and rel[1] < -0.01
    sensor = paper.sweep(paper.SensorLevelCase(), "dither_amplitude_deg", [0.01, 45.0])
    rel = sensor.simulated / sensor.formula - 1
    assert abs(rel[0]) < 1e-4 and rel[1] < -0.05
    bessel = paper.sweep(
        paper.SensorLevelCase(), "dither_amplitude_deg", [45.0], exact_formula=True
    )
    assert bessel.simulated[0] == pytest.approx(bessel.formula[0], rel=2e-3)


def test_first_order_flexure_against_exact_axes_at_large_tilts() -> None:
    """A 1 deg flexure angle: the exact axes of eqs. (22)-(24) differ from eq. (26)."""
    small = paper.evaluate(paper.ConstantAccelerationCase(gamma_arcsec=50.0))
    large = paper.evaluate(paper.ConstantAccelerationCase(gamma_arcsec=3600.0))
    rel_small = small.simulated_deg_per_hr / small.formula_deg_per_hr - 1
    rel_large = large.simulated_deg_per_hr / large.formula_deg_per_hr - 1
    assert abs(rel_small) < 1e-3
    assert abs(rel_large) > 10 * abs(rel_small)
