"""From a scenario to a data set: truth, IMU increments with sensor errors, aiding, one file.

Every random stream derives from the scenario's seed (or the one given):
``SeedSequence(seed, spawn_key=(k,))`` with a fixed ``k`` per purpose, so a
stream never shifts when another is switched off, and the same seed gives
the same file, byte for byte. The IMU is generated and written in chunks of
:data:`CHUNK` samples, so memory does not grow with the duration.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from flexobs import __version__
from flexobs.datasets import scenario as sc
from flexobs.datasets.data import (
    AttitudeStream,
    DatasetInfo,
    FixedPositionStream,
    GnssStream,
    ImuChunk,
    SensorModel,
    StatedInitialState,
    Truth,
    ZeroVelocityStream,
)
from flexobs.datasets.h5io import DatasetWriter
from flexobs.datasets.mission import Mission, Segment
from flexobs.datasets.truth import TruthTrajectory, quadrature_nodes
from flexobs.datasets.vibration import (
    AccelerationPsd,
    PhaseLevel,
    RandomVibration,
    Sinusoids,
    SweptSine,
    VibrationSource,
)
from flexobs.models import units
from flexobs.models.earth import FlatEarth, Wgs84
from flexobs.models.flexure import FlexureCoefficients
from flexobs.models.isolator import Isolator
from flexobs.models.rotations import dcm_to_quat, quat_multiply, rotvec_to_quat
from flexobs.models.sensors import ImuCorruptor, ImuErrorSpec

FloatArray = NDArray[np.float64]

CHUNK: Final = 1 << 15
"""IMU samples generated and written at once."""

RANDOM_NODES: Final = 3
"""Gauss-Legendre nodes per spline knot interval for random vibration."""

# spawn keys of the random streams
_VIBRATION, _SENSOR_DRAW, _SENSOR_NOISE, _GNSS, _ATTITUDE, _ZUPT, _FIXED = range(7)


def _stream(seed: int, key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(key,))


def phase_windows(scn: sc.Scenario) -> dict[str, list[list[float]]]:
    """Time windows of each flight phase, consecutive segments of one phase merged."""
    out: dict[str, list[list[float]]] = {}
    t = 0.0
    for seg in scn.mission.segment:
        windows = out.setdefault(seg.phase, [])
        if windows and abs(windows[-1][1] - t) < 1e-9:
            windows[-1][1] = t + seg.duration_s
        else:
            windows.append([t, t + seg.duration_s])
        t += seg.duration_s
    return out


def build_mission(scn: sc.Scenario) -> Mission:
    d = units.DEG
    return Mission(
        tuple(
            Segment(
                duration=s.duration_s,
                speed=s.speed_m_per_s,
                heading_change=s.heading_change_deg * d,
                flight_path=s.flight_path_deg * d,
                angle_of_attack=s.angle_of_attack_deg * d,
                airborne=s.airborne,
                phase=s.phase,
            )
            for s in scn.mission.segment
        ),
        heading=scn.mission.initial_heading_deg * d,
        speed=scn.mission.initial_speed_m_per_s,
    )


def knot_rate(scn: sc.Scenario) -> float:
    """Random-vibration knot rate: the requested one rounded to a multiple of the IMU rate."""
    ratio = max(1, round(scn.vibration.knot_rate_hz / scn.imu.rate_hz))
    return ratio * scn.imu.rate_hz


def build_vibration(scn: sc.Scenario, seed: int) -> tuple[VibrationSource, ...]:
    v = scn.vibration
    iso = Isolator(
        mass=v.isolator.mass_kg,
        inertia=np.array(v.isolator.inertia_kg_m2),
        translation_hz=np.array(v.isolator.translation_hz),
        rotation_hz=np.array(v.isolator.rotation_hz),
        damping_ratio=v.isolator.damping_ratio,
        cg_offset=np.array(v.isolator.cg_offset_m),
        mounting=np.array(v.isolator.mounting_deg) * units.DEG,
    )
    sources: list[VibrationSource] = []
    windows = phase_windows(scn)
    if v.random:
        psds, levels = [], []
        for r in v.random:
            psds.append(AccelerationPsd(tuple(r.psd_hz), tuple(r.psd_g2_per_hz), r.axis_scale))
            spans = sorted((w[0], w[1]) for p in r.phases for w in windows[p])
            levels.append(PhaseLevel(tuple(spans), ramp=v.ramp_s))
        sources.append(
            RandomVibration(
                tuple(psds),
                tuple(levels),
                iso,
                _stream(seed, _VIBRATION),
                knot_rate_hz=knot_rate(scn),
            )
        )
    for s in v.sine:
        sources.append(
            Sinusoids(
                (s.frequency_hz,),
                (np.array(s.accel_g) * units.G0,),
                (np.array(s.accel_phase_deg) * units.DEG,),
                (np.array(s.rotation_arcsec) * units.ARCSEC,),
                (np.array(s.rotation_phase_deg) * units.DEG,),
                window=s.window_s,
                ramp=s.ramp_s,
            )
        )
    for w in v.sweep:
        sources.append(
            SweptSine(
                w.start_hz,
                w.end_hz,
                w.window_s[0],
                w.window_s[1],
                np.array(w.accel_g) * units.G0,
                np.array(w.rotation_arcsec) * units.ARCSEC,
                log=w.log,
            )
        )
    return tuple(sources)


def top_frequency(scn: sc.Scenario, *, random: bool = True) -> float:
    """Highest vibration frequency of the scenario, Hz (0 without vibration)."""
    v = scn.vibration
    tops = [r.psd_hz[-1] for r in v.random] if random else []
    tops += [s.frequency_hz for s in v.sine]
    tops += [max(w.start_hz, w.end_hz) for w in v.sweep]
    return max(tops, default=0.0)


def build_imu_spec(scn: sc.Scenario) -> ImuErrorSpec:
    imu = scn.imu
    flexure = FlexureCoefficients.from_arcsec_per_g(
        {str(k): v for k, v in imu.flexure_arcsec_per_g.items()}
    )
    if imu.grade == "perfect":
        spec = ImuErrorSpec(flexure=flexure)
    else:
        spec = ImuErrorSpec.preset(imu.grade, flexure=flexure)
    spec = spec.with_datasheet_overrides(**imu.datasheet_overrides())
    if not imu.quantization:
        spec = dataclasses.replace(
            spec,
            gyro=dataclasses.replace(spec.gyro, quantization=0.0),
            accel=dataclasses.replace(spec.accel, quantization=0.0),
        )
    return spec


@dataclass(frozen=True)
class Simulation:
    """Everything a scenario turns into, ready to run."""

    scenario: sc.Scenario
    text: str
    seed: int
    duration: float
    truth: TruthTrajectory
    spec: ImuErrorSpec
    nodes: int
    pieces: int

    @property
    def h(self) -> float:
        return 1.0 / self.scenario.imu.rate_hz

    @property
    def samples(self) -> int:
        return math.floor(self.duration * self.scenario.imu.rate_hz + 1e-9)


def prepare(
    scn: sc.Scenario, text: str, *, seed: int | None = None, duration: float | None = None
) -> Simulation:
    """Build the truth trajectory and the sensor model of a scenario."""
    seed = scn.seed if seed is None else seed
    total = scn.duration_s
    if duration is not None:
        if not 0 < duration <= total:
            raise ValueError(f"duration {duration} s is outside (0, {total}] s of the mission")
        total = duration
    e = scn.earth
    if e.model == "wgs84":
        earth_model: Wgs84 | FlatEarth = Wgs84()
        start = np.array([e.start_lat_deg * units.DEG, e.start_lon_deg * units.DEG, e.start_alt_m])
    else:
        earth_model = FlatEarth(e.gravity_m_per_s2)
        start = np.array([0.0, 0.0, -e.start_alt_m])
    truth = TruthTrajectory(
        build_mission(scn), earth_model, start, build_vibration(scn, seed), span=total
    )
    h = 1.0 / scn.imu.rate_hz
    if scn.vibration.random:
        # Within a knot interval the spline terms are polynomials: three nodes per
        # interval (exact to degree 5) hold dtheta and dv to nine nodes within
        # 1e-13 and the degree-7 products f_i w_i within 1e-10; tones need the rule.
        pieces = round(knot_rate(scn) / scn.imu.rate_hz)
        nodes = max(RANDOM_NODES, quadrature_nodes(top_frequency(scn, random=False), h / pieces))
    else:
        pieces = 1
        nodes = quadrature_nodes(top_frequency(scn), h)
    return Simulation(scn, text, seed, total, truth, build_imu_spec(scn), nodes, pieces)


def _aiding_times(rate: float, t0: float, t1: float) -> FloatArray:
    """Times ``k / rate`` in ``(t0, t1]``; adjacent spans share no time.

    Both ends are rounded the same way, so the end of one chunk and the start
    of the next (the same float) split the grid without overlap.
    """
    k0 = math.floor(t0 * rate + 1e-6) + 1
    k1 = math.floor(t1 * rate + 1e-6)
    return np.arange(k0, k1 + 1, dtype=float) / rate


def _in_phases(
    t: FloatArray, windows: dict[str, list[list[float]]], phases: list[str]
) -> NDArray[np.bool_]:
    if not phases:
        return np.ones(t.shape, dtype=bool)
    keep = np.zeros(t.shape, dtype=bool)
    for p in phases:
        for a, b in windows.get(p, []):
            keep |= (t >= a) & (t <= b)
    return keep


def run(
    sim: Simulation, path: str | Path, progress: Callable[[int], object] | None = None
) -> DatasetInfo:
    """Generate the data set of ``sim`` into the HDF5 file ``path`` (atomically)."""
    scn, truth, h = sim.scenario, sim.truth, sim.h
    rng_draw = np.random.default_rng(_stream(sim.seed, _SENSOR_DRAW))
    errors = sim.spec.draw(rng_draw)
    corruptor = ImuCorruptor(errors, _stream(sim.seed, _SENSOR_NOISE), h)
    windows = phase_windows(scn)
    t0 = np.zeros(1)
    k0 = truth.kinematics(t0)
    info = DatasetInfo(
        frame=scn.earth.model,
        imu_rate_hz=scn.imu.rate_hz,
        gravity=scn.earth.gravity_m_per_s2 if scn.earth.model == "flat" else 0.0,
        sensor_model=SensorModel.from_spec(sim.spec, scn.imu.grade),
        truth_parameters={
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in errors.as_dict().items()
        },
        scenario_name=scn.name,
        scenario_text=sim.text,
        seed=sim.seed,
        flexobs_version=__version__,
        initial=StatedInitialState(
            t=0.0,
            position=np.asarray(k0.position[0], dtype=float),
            velocity_n=np.asarray(k0.v_n[0], dtype=float),
            q_nb=np.asarray(truth.attitude_quat(t0)[0], dtype=float),
        ),
        phases=windows,
    )
    streams = _Aiding(sim, windows)
    with DatasetWriter(path, info) as writer:
        for start, count in _chunks(sim.samples, CHUNK):
            t_end = h * np.arange(start + 1, start + count + 1, dtype=np.float64)
            inc = truth.increments(t_end, h, sim.nodes, sim.pieces)
            dtheta, dv = corruptor.apply(inc.dtheta, inc.dv, inc.dphi, inc.moments())
            writer.append_imu(ImuChunk(t_end, dtheta, dv))
            t_a, t_b = start * h, (start + count) * h
            writer.append_truth(
                _truth_between(truth, scn.truth.rate_hz, t_a, t_b, corruptor.bias, start, h)
            )
            streams.add(t_a, t_b)
            if progress is not None:
                progress(count)
        streams.write(writer)
    return info


def _truth_between(
    truth: TruthTrajectory,
    rate: float,
    t_a: float,
    t_b: float,
    bias: FloatArray,
    start: int,
    h: float,
) -> Truth:
    """Truth in ``(t_a, t_b]`` (and at 0 for the first chunk).

    ``bias`` (n, 2, 3) is the IMU's total bias over the chunk's samples, the
    first of which is sample ``start``; each truth time takes that of the
    sample ending there (at 0, the first sample's).
    """
    t = _aiding_times(rate, t_a, t_b)
    if t_a == 0.0:
        t = np.concatenate([[0.0], t])
    position, v_n, C_nb = truth.pose(t)
    k = np.clip(np.rint(t / h).astype(np.int64) - 1 - start, 0, bias.shape[0] - 1)
    return Truth(t, position, v_n, dcm_to_quat(C_nb), bias[k, 0], bias[k, 1])


class _Aiding:
    """Aiding measurements, generated chunk by chunk from their own random streams."""

    def __init__(self, sim: Simulation, windows: dict[str, list[list[float]]]) -> None:
        self.sim = sim
        self.windows = windows
        s = sim.seed
        self.rng = {
            k: np.random.default_rng(_stream(s, k)) for k in (_GNSS, _ATTITUDE, _ZUPT, _FIXED)
        }
        self.parts: dict[str, list[tuple[FloatArray, ...]]] = {
            "gnss": [],
            "att": [],
            "zupt": [],
            "fixed": [],
        }

    def add(self, t_a: float, t_b: float) -> None:
        scn, truth = self.sim.scenario, self.sim.truth
        if scn.gnss is not None:
            g = scn.gnss
            t = _aiding_times(g.rate_hz, t_a, t_b)
            for a, b in g.outages_s:
                t = t[(t < a) | (t > b)]
            if t.size:
                # the antenna is on the airframe, not on the isolated instrument block: it
                # follows the vehicle's motion, without the block's vibration
                slow, C_nv, v_v, p_v, _, _ = truth.vehicle_terms(t)
                lever = np.asarray(g.lever_arm_m)
                pos = truth.earth.displace(p_v, np.einsum("nij,j->ni", C_nv, lever))
                vel = v_v + np.einsum("nij,nj->ni", C_nv, np.cross(slow.w, lever))
                sp = np.asarray(g.position_sigma_m)
                sv = np.asarray(g.velocity_sigma_m_per_s)
                # six draws per epoch, in epoch order: the same numbers whatever the chunking
                noise = self.rng[_GNSS].standard_normal((t.size, 6))
                noise_p, noise_v = noise[:, :3] * sp, noise[:, 3:] * sv
                self.parts["gnss"].append(
                    (
                        t,
                        truth.earth.displace(pos, noise_p),
                        np.broadcast_to(sp, (t.size, 3)),
                        vel + noise_v,
                        np.broadcast_to(sv, (t.size, 3)),
                    )
                )
        if scn.attitude_reference is not None:
            ref = scn.attitude_reference
            t = _aiding_times(ref.rate_hz, t_a, t_b)
            if t.size:
                sig = np.asarray(ref.sigma_arcsec) * units.ARCSEC
                noise = self.rng[_ATTITUDE].standard_normal((t.size, 3)) * sig
                q = quat_multiply(truth.attitude_quat(t), rotvec_to_quat(noise))
                self.parts["att"].append((t, q, np.broadcast_to(sig, (t.size, 3))))
        if scn.zero_velocity is not None:
            z = scn.zero_velocity
            t = _aiding_times(z.rate_hz, t_a, t_b)
            t = t[_in_phases(t, self.windows, z.phases)]
            if t.size:
                # the measured velocity carries the noise the stream states, so its
                # innovations can be held to the chi-square distribution
                noise = self.rng[_ZUPT].standard_normal((t.size, 3)) * z.sigma_m_per_s
                v = truth.kinematics(t).v_n + noise
                self.parts["zupt"].append((t, np.full(t.size, z.sigma_m_per_s), v))
        if scn.fixed_position is not None:
            f = scn.fixed_position
            t = _aiding_times(f.rate_hz, t_a, t_b)
            t = t[_in_phases(t, self.windows, f.phases)]
            if t.size:
                k = truth.kinematics(t)
                noise = self.rng[_FIXED].standard_normal((t.size, 3)) * f.sigma_m
                self.parts["fixed"].append(
                    (t, truth.earth.displace(k.position, noise), np.full(t.size, f.sigma_m))
                )

    def write(self, writer: DatasetWriter) -> None:
        def cat(name: str, i: int) -> FloatArray:
            return np.concatenate([p[i] for p in self.parts[name]])

        scn = self.sim.scenario
        if self.parts["gnss"] and scn.gnss is not None:
            vel = scn.gnss.velocity
            writer.write_gnss(
                GnssStream(
                    cat("gnss", 0),
                    cat("gnss", 1),
                    cat("gnss", 2),
                    cat("gnss", 3) if vel else None,
                    cat("gnss", 4) if vel else None,
                    np.asarray(scn.gnss.lever_arm_m, dtype=float),
                )
            )
        if self.parts["att"]:
            writer.write_attitude_reference(
                AttitudeStream(cat("att", 0), cat("att", 1), cat("att", 2))
            )
        if self.parts["zupt"]:
            writer.write_zero_velocity(
                ZeroVelocityStream(cat("zupt", 0), cat("zupt", 1), cat("zupt", 2))
            )
        if self.parts["fixed"]:
            writer.write_fixed_position(
                FixedPositionStream(cat("fixed", 0), cat("fixed", 1), cat("fixed", 2))
            )


def _chunks(n: int, size: int) -> Iterator[tuple[int, int]]:
    for start in range(0, n, size):
        yield start, min(size, n - start)
