"""HDF5 data sets: round trips, chunked I/O, reproducible bytes, atomic writes, bad files.

Arrays are built here at navigation-grade magnitudes for 2 kHz: angle increments about
1e-6 rad, velocity increments about 5e-3 m/s, plus seeded noise.
"""

from __future__ import annotations

import dataclasses
import filecmp
import hashlib
import itertools
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from flexobs import __version__
from flexobs.datasets.data import (
    SCHEMA_VERSION,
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
from flexobs.datasets.h5io import CHUNK_ROWS, DatasetWriter, open_dataset
from flexobs.errors import DataError
from flexobs.models.sensors import ImuErrorSpec

RATE_HZ = 2000.0
N = 20_000  # 10 s at 2 kHz: IMU span [0.0, 10.0] s


def make_imu(n: int = N, seed: int = 0) -> ImuChunk:
    rng = np.random.default_rng(seed)
    t = np.arange(1, n + 1) / RATE_HZ
    dtheta = np.array([1e-6, -2e-7, 5e-7]) + 1e-8 * rng.standard_normal((n, 3))
    dv = np.array([1e-4, 2e-4, -9.80665 / RATE_HZ]) + 1e-6 * rng.standard_normal((n, 3))
    return ImuChunk(t, dtheta, dv)


def unit_quats(m: int, rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal((m, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def positions(m: int, frame: str, rng: np.random.Generator) -> np.ndarray:
    if frame == "wgs84":
        base = np.array([0.65, 2.2, 120.0])
        return base + np.array([1e-7, 1e-7, 1.0]) * rng.standard_normal((m, 3))
    return 10.0 * rng.standard_normal((m, 3))


def make_streams(frame: str, seed: int = 1) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    t1 = np.arange(0.0, 10.0 + 1e-9, 1.0)  # 1 Hz, from the start of the first IMU interval
    m = t1.shape[0]
    t_truth = np.arange(0, N + 1, 20) / RATE_HZ  # 100 Hz
    k = t_truth.shape[0]
    return {
        "gnss": GnssStream(
            t=t1,
            position=positions(m, frame, rng),
            position_sigma=np.full((m, 3), 2.0),
            velocity=0.1 * rng.standard_normal((m, 3)),
            velocity_sigma=np.full((m, 3), 0.05),
            lever_arm_b=np.array([0.5, -0.2, -1.1]),
        ),
        "attitude_reference": AttitudeStream(
            t=t1[:-1] + 0.25, q_nb=unit_quats(m - 1, rng), sigma=np.full((m - 1, 3), 1e-3)
        ),
        "zero_velocity": ZeroVelocityStream(t=np.array([0.5, 1.5, 2.5]), sigma=np.full(3, 1e-3)),
        "fixed_position": FixedPositionStream(
            t=np.array([1.0, 2.0]),
            position=positions(2, frame, rng),
            sigma=np.full((2, 3), 0.01),
        ),
        "truth": Truth(
            t=t_truth,
            position=positions(k, frame, rng),
            velocity_n=rng.standard_normal((k, 3)),
            q_nb=unit_quats(k, rng),
        ),
    }


def make_info(frame: str, seed: int | None = 42) -> DatasetInfo:
    return DatasetInfo(
        frame=frame,  # type: ignore[arg-type]
        imu_rate_hz=RATE_HZ,
        gravity=9.80665 if frame == "flat" else 0.0,
        sensor_model=SensorModel.from_spec(
            ImuErrorSpec.preset("tactical"), "tactical", ("gyro_arw",)
        ),
        truth_parameters={"beta": np.arange(6) * 1e-7, "seeded": True, "nested": {"a": [1, 2]}},
        scenario_name="static_1h",
        scenario_text='[scenario]\nname = "static_1h"\nduration_s = 10.0\n# ünïcode\n',
        seed=seed,
        initial=StatedInitialState(
            t=0.0,
            position=np.array([0.65, 2.2, 120.0]) if frame == "wgs84" else np.array([1.0, 2, 3]),
            velocity_n=np.array([0.5, -0.25, 0.0]),
            q_nb=np.array([0.0, 0.0, math.sin(0.3), math.cos(0.3)]),
            attitude_sigma=np.array([1e-4, 1e-4, 1e-3]),
        ),
    )


def write(
    path: Path,
    info: DatasetInfo,
    imu: ImuChunk,
    streams: dict[str, Any] | None = None,
    pieces: list[int] | None = None,
) -> None:
    """Write a data set; ``pieces`` gives the lengths of the IMU chunks appended in turn."""
    streams = streams or {}
    bounds = np.cumsum([0, *(pieces or [len(imu)])])
    with DatasetWriter(path, info) as w:
        for a, b in itertools.pairwise(bounds):
            w.append_imu(ImuChunk(imu.t[a:b], imu.dtheta[a:b], imu.dv[a:b]))
        if "gnss" in streams:
            w.write_gnss(streams["gnss"])
        if "attitude_reference" in streams:
            w.write_attitude_reference(streams["attitude_reference"])
        if "zero_velocity" in streams:
            w.write_zero_velocity(streams["zero_velocity"])
        if "fixed_position" in streams:
            w.write_fixed_position(streams["fixed_position"])
        if "truth" in streams:
            w.write_truth(streams["truth"])


def assert_same(a: Any, b: Any) -> None:
    """Dataclasses of arrays equal bit for bit (None fields included)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if x is None or y is None:
            assert x is None and y is None, f.name
        else:
            np.testing.assert_array_equal(x, y, err_msg=f.name)
            assert np.asarray(y).dtype == np.float64


def jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in d.items()}


def only_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --- round trips ----------------------------------------------------------------------------


@pytest.mark.parametrize(("frame", "seed"), [("flat", 42), ("wgs84", None), ("wgs84", 2**100)])
def test_round_trip_every_stream(tmp_path: Path, frame: str, seed: int | None) -> None:
    path = tmp_path / "run.h5"
    info, imu, streams = make_info(frame, seed), make_imu(), make_streams(frame)
    write(path, info, imu, streams)
    with open_dataset(path) as ds:
        expected = dataclasses.replace(
            info,
            flexobs_version=__version__,
            truth_parameters=jsonable(info.truth_parameters),
        )
        assert ds.info == expected
        assert ds.info.seed == seed
        assert ds.imu_count == N
        assert ds.gaps == []
        assert_same(ds.read_imu(), imu)
        assert_same(ds.gnss, streams["gnss"])
        assert_same(ds.attitude_reference, streams["attitude_reference"])
        assert_same(ds.zero_velocity, streams["zero_velocity"])
        assert_same(ds.fixed_position, streams["fixed_position"])
        assert_same(ds.truth, streams["truth"])
    with h5py.File(path) as f:
        assert f["gnss/position"].attrs["units"] == ("m" if frame == "flat" else "rad, rad, m")
        assert f["imu/dtheta"].attrs["units"] == "rad"
        assert f["imu/dtheta"].attrs["frame"] == "body frd"
        assert ("seed" in f.attrs) == (seed is not None)
        assert ("gravity" in f.attrs) == (frame == "flat")
        assert f["imu/t"].chunks == (CHUNK_ROWS,)
        assert f["imu/dv"].maxshape == (None, 3)


def test_absent_streams_are_absent(tmp_path: Path) -> None:
    path = tmp_path / "imu_only.h5"
    gnss = dataclasses.replace(make_streams("flat")["gnss"], velocity=None, velocity_sigma=None)
    info = dataclasses.replace(make_info("flat"), initial=None)
    write(path, info, make_imu(), {"gnss": gnss})
    with open_dataset(path) as ds:
        assert ds.info.initial is None
        assert ds.attitude_reference is None
        assert ds.zero_velocity is None
        assert ds.fixed_position is None
        assert ds.truth is None
        assert ds.gnss is not None
        assert ds.gnss.velocity is None and ds.gnss.velocity_sigma is None
    with h5py.File(path) as f:
        assert sorted(k for k in f if isinstance(f[k], h5py.Group)) == ["gnss", "imu"]
        assert "velocity" not in f["gnss"]


def test_chunked_append_equals_one_write(tmp_path: Path) -> None:
    n = 2 * CHUNK_ROWS + 1234  # crosses HDF5 chunk boundaries
    imu, info = make_imu(n), make_info("flat")
    write(tmp_path / "one.h5", info, imu)
    write(tmp_path / "many.h5", info, imu, pieces=[1, 999, CHUNK_ROWS, 7, n - CHUNK_ROWS - 1007])
    with open_dataset(tmp_path / "one.h5") as a, open_dataset(tmp_path / "many.h5") as b:
        assert_same(a.read_imu(), b.read_imu())
        assert_same(b.read_imu(), imu)
    # Written in fixed blocks whatever the pieces, so even the bytes agree.
    assert filecmp.cmp(tmp_path / "one.h5", tmp_path / "many.h5", shallow=False)


def test_truth_appended_in_chunks_equals_one_write(tmp_path: Path) -> None:
    info, imu, truth = make_info("wgs84"), make_imu(), make_streams("wgs84")["truth"]
    write(tmp_path / "whole.h5", info, imu, {"truth": truth})
    with DatasetWriter(tmp_path / "chunks.h5", info) as w:
        w.append_imu(imu)
        for a in range(0, len(truth.t), 300):
            w.append_truth(
                Truth(
                    *(
                        getattr(truth, f)[a : a + 300]
                        for f in ("t", "position", "velocity_n", "q_nb")
                    )
                )
            )
    with open_dataset(tmp_path / "chunks.h5") as ds:
        assert_same(ds.truth, truth)
    assert filecmp.cmp(tmp_path / "whole.h5", tmp_path / "chunks.h5", shallow=False)


@pytest.mark.parametrize("chunk_size", [333, 1000, CHUNK_ROWS, CHUNK_ROWS + 1, 10**7])
def test_iter_imu_concatenates_to_the_data(tmp_path: Path, chunk_size: int) -> None:
    n = CHUNK_ROWS + 4321
    imu = make_imu(n)
    write(tmp_path / "run.h5", make_info("flat"), imu)
    with open_dataset(tmp_path / "run.h5") as ds:
        chunks = list(ds.iter_imu(chunk_size))
    assert all(len(c) == chunk_size for c in chunks[:-1])
    assert 0 < len(chunks[-1]) <= chunk_size
    joined = ImuChunk(
        *(np.concatenate([getattr(c, f) for c in chunks]) for f in ("t", "dtheta", "dv"))
    )
    assert_same(joined, imu)


def test_read_imu_slices(tmp_path: Path) -> None:
    imu = make_imu()
    write(tmp_path / "run.h5", make_info("flat"), imu)
    with open_dataset(tmp_path / "run.h5") as ds:
        part = ds.read_imu(100, 250)
        np.testing.assert_array_equal(part.dv, imu.dv[100:250])
        np.testing.assert_array_equal(ds.read_imu(-10).t, imu.t[-10:])
        assert len(ds.read_imu(500, 100)) == 0
        with pytest.raises(ValueError, match="chunk_size"):
            next(ds.iter_imu(0))


def test_identical_input_gives_identical_bytes(tmp_path: Path) -> None:
    info, imu, streams = make_info("wgs84"), make_imu(), make_streams("wgs84")
    write(tmp_path / "a.h5", info, imu, streams)
    time.sleep(1.1)  # HDF5 timestamps have a resolution of one second
    write(tmp_path / "b.h5", info, imu, streams)
    assert filecmp.cmp(tmp_path / "a.h5", tmp_path / "b.h5", shallow=False)
    digest = [hashlib.sha256((tmp_path / n).read_bytes()).hexdigest() for n in ("a.h5", "b.h5")]
    assert digest[0] == digest[1]


# --- atomic writes --------------------------------------------------------------------------


def test_exception_in_writer_leaves_nothing(tmp_path: Path) -> None:
    imu = make_imu()
    with (
        pytest.raises(RuntimeError, match="killed"),
        DatasetWriter(tmp_path / "run.h5", make_info("flat")) as w,
    ):
        w.append_imu(imu)
        raise RuntimeError("killed")
    assert only_files(tmp_path) == []


def test_exception_in_writer_keeps_the_older_file(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    write(path, make_info("flat"), make_imu(seed=5))
    before = path.read_bytes()
    with pytest.raises(RuntimeError), DatasetWriter(path, make_info("flat")) as w:
        w.append_imu(make_imu(seed=6))
        raise RuntimeError("killed")
    assert path.read_bytes() == before
    assert only_files(tmp_path) == ["run.h5"]


def test_bad_data_in_writer_leaves_older_file(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    write(path, make_info("flat"), make_imu(seed=5))
    before = path.read_bytes()
    imu = make_imu()
    imu.dtheta[4410, 1] = np.nan
    with pytest.raises(DataError) as err, DatasetWriter(path, make_info("flat")) as w:
        w.append_imu(imu)
    msg = str(err.value)
    assert str(path) in msg and "/imu/dtheta" in msg and "index 4410 (t = 2.2055 s)" in msg
    assert path.read_bytes() == before
    assert only_files(tmp_path) == ["run.h5"]


def test_writer_checks_when_the_block_ends(tmp_path: Path) -> None:
    """Checks that need the whole IMU (span, any samples at all) run on exit."""
    path = tmp_path / "run.h5"
    with pytest.raises(DataError, match="no IMU samples"), DatasetWriter(path, make_info("flat")):
        pass
    gnss = make_streams("flat")["gnss"]
    gnss = dataclasses.replace(gnss, t=gnss.t + 5.0)
    with pytest.raises(DataError, match=r"/gnss/t: index 6 \(t = 11.0 s\): time 11.0 s outside"):
        with DatasetWriter(path, make_info("flat")) as w:
            w.write_gnss(gnss)
            w.append_imu(make_imu())
    assert only_files(tmp_path) == []


def test_writer_checks_time_across_chunks(tmp_path: Path) -> None:
    imu = make_imu()
    with pytest.raises(DataError, match=r"/imu/t: index 100 \(t = 0.0005 s\): time not strictly"):
        with DatasetWriter(tmp_path / "run.h5", make_info("flat")) as w:
            w.append_imu(ImuChunk(imu.t[:100], imu.dtheta[:100], imu.dv[:100]))
            w.append_imu(imu)
    assert only_files(tmp_path) == []


def test_writer_rejects_bad_info(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="/@gravity"):
        DatasetWriter(tmp_path / "run.h5", dataclasses.replace(make_info("flat"), gravity=0.0))
    with pytest.raises(DataError, match="/imu_model: not a SensorModel"):
        DatasetWriter(
            tmp_path / "run.h5",
            dataclasses.replace(make_info("flat"), sensor_model={"x": 1.0}),  # type: ignore[arg-type]
        )
    bad_initial = dataclasses.replace(
        make_info("flat"),
        initial=StatedInitialState(
            t=0.0, position=np.zeros(3), velocity_n=np.zeros(3), q_nb=np.array([0.0, 0.0, 0.0, 2.0])
        ),
    )
    with pytest.raises(DataError, match=r"/initial_state/q_nb: index 0 .*quaternion not unit"):
        with DatasetWriter(tmp_path / "run.h5", bad_initial) as w:
            w.append_imu(make_imu())
    late = dataclasses.replace(
        make_info("flat"),
        initial=StatedInitialState(t=11.0, position=np.zeros(3), velocity_n=np.zeros(3)),
    )
    with pytest.raises(DataError, match=r"/initial_state/t: index 0 .*outside the IMU span"):
        with DatasetWriter(tmp_path / "run.h5", late) as w:
            w.append_imu(make_imu())
    assert only_files(tmp_path) == []


# --- bad files ------------------------------------------------------------------------------


def _set(dataset: str, index: Any, value: Any) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        f[dataset][index] = value

    return edit


def _replace(dataset: str, data: Callable[[np.ndarray], np.ndarray]) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        old = f[dataset]
        attrs = dict(old.attrs)
        new_data = data(old[...])
        del f[dataset]
        ds = f.create_dataset(dataset, data=new_data)
        ds.attrs.update(attrs)

    return edit


def _attr(obj: str, name: str, value: Any) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        f[obj].attrs[name] = value

    return edit


def _del_attr(obj: str, name: str) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        del f[obj].attrs[name]

    return edit


def _delete(obj: str) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        del f[obj]

    return edit


def _json(name: str, value: dict[str, Any]) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        del f[name]
        f.create_dataset(name, data=json.dumps(value), dtype=h5py.string_dtype())

    return edit


def _scale_quat(f: h5py.File) -> None:
    f["attitude_reference/q_nb"][2] = f["attitude_reference/q_nb"][2] * 1.01


def _decreasing(f: h5py.File) -> None:
    f["imu/t"][500] = f["imu/t"][499] - 1e-4


def _duplicate(f: h5py.File) -> None:
    f["imu/t"][600] = f["imu/t"][599]


# (edit, expected pieces of the message besides the file name)
BAD_FILES: dict[str, tuple[Callable[[h5py.File], None], list[str]]] = {
    "nan_dtheta": (
        _set("imu/dtheta", (4410, 2), np.nan),
        ["/imu/dtheta", "index 4410 (t = 2.2055 s)", "not finite (nan)"],
    ),
    "inf_dv": (
        _set("imu/dv", (123, 0), np.inf),
        ["/imu/dv", "index 123 (t = 0.062 s)", "not finite (inf)"],
    ),
    "decreasing_time": (_decreasing, ["/imu/t", "index 500", "time not strictly increasing"]),
    "duplicate_time": (
        _duplicate,
        ["/imu/t", "index 600 (t = 0.3 s)", "time not strictly increasing"],
    ),
    "missing_dv": (_delete("imu/dv"), ["/imu/dv", "missing data set"]),
    "missing_attribute": (_del_attr("/", "frame"), ["/@frame", "missing attribute"]),
    "zero_rate": (_attr("/", "imu_rate_hz", 0.0), ["/@imu_rate_hz", "not positive"]),
    "wrong_shape": (
        _replace("imu/dv", lambda a: a[:, :2]),
        ["/imu/dv", f"shape ({N}, 2), expected ({N}, 3)"],
    ),
    "mismatched_lengths": (
        _replace("imu/dtheta", lambda a: a[:-1]),
        ["/imu/dtheta", f"length {N - 1}, expected {N}"],
    ),
    "float32": (
        _replace("imu/dv", lambda a: a.astype(np.float32)),
        ["/imu/dv", "dtype float32, expected float64"],
    ),
    "schema_too_new": (
        _attr("/", "schema_version", SCHEMA_VERSION + 1),
        ["/@schema_version", f"written by a newer flexobs (schema {SCHEMA_VERSION + 1}"],
    ),
    "gnss_outside_span": (
        _set("gnss/t", -1, 812.0),
        ["/gnss/t", "index 10 (t = 812.0 s)", "time 812.0 s outside the IMU span [0.0, 10.0] s"],
    ),
    "negative_sigma": (
        _set("gnss/position_sigma", (3, 1), -0.5),
        ["/gnss/position_sigma", "index 3 (t = 3.0 s)", "sigma not positive (-0.5)"],
    ),
    "zero_sigma": (
        _set("zero_velocity/sigma", 1, 0.0),
        ["/zero_velocity/sigma", "index 1", "sigma not positive"],
    ),
    "non_unit_quaternion": (
        _scale_quat,
        ["/attitude_reference/q_nb", "index 2 (t = 2.25 s)", "quaternion not unit (norm 1.01"],
    ),
    "wrong_units": (
        _attr("imu/dtheta", "units", "deg/s"),
        ["/imu/dtheta", "units 'deg/s', expected 'rad'"],
    ),
    "wrong_position_units": (
        _attr("gnss/position", "units", "m"),
        ["/gnss/position", "units 'm', expected 'rad, rad, m'"],
    ),
    "degrees_latitude": (
        _set("gnss/position", (4, 0), 37.5),
        ["/gnss/position", "index 4", "latitude 37.5"],
    ),
    "truth_time": (
        _set("truth/t", 7, 0.0),
        ["/truth/t", "index 7", "time not strictly increasing"],
    ),
    "missing_imu": (_delete("imu"), ["/imu", "missing group"]),
    "unknown_group": (lambda f: f.create_group("extra"), ["/extra", "unknown member"]),
    "bad_json": (
        lambda f: (
            f.__delitem__("imu_model"),
            f.create_dataset("imu_model", data="{oops", dtype=h5py.string_dtype()),
        ),
        ["/imu_model", "not valid JSON"],
    ),
    "sensor_model_unknown_key": (
        _json("imu_model", {"gyro_arw": 1e-6, "gyro_drift": 1.0}),
        ["/imu_model.gyro_drift", "unknown key"],
    ),
    "sensor_model_negative": (
        _json("imu_model", {"accel_vrw": -1e-3}),
        ["/imu_model.accel_vrw", "must be finite and >= 0 (-0.001)"],
    ),
    "sensor_model_text": (
        _json("imu_model", {"gyro_arw": "fast"}),
        ["/imu_model.gyro_arw", "not a number ('fast')"],
    ),
    "sensor_model_instability_without_time": (
        _json("imu_model", {"gyro_bias_instability": 1e-7}),
        ["/imu_model", "bias_correlation_time must be > 0"],
    ),
    "initial_two_rows": (
        _replace("initial_state/t", lambda a: np.array([0.0, 1.0])),
        ["/initial_state/position", "length 1, expected 2"],
    ),
    "initial_velocity_nan": (
        _set("initial_state/velocity_n", (0, 1), np.nan),
        ["/initial_state/velocity_n", "index 0 (t = 0.0 s)", "not finite (nan)"],
    ),
    "initial_sigma_negative": (
        _set("initial_state/attitude_sigma", (0, 2), -1e-3),
        ["/initial_state/attitude_sigma", "sigma not positive"],
    ),
    "initial_latitude_degrees": (
        _set("initial_state/position", (0, 0), 37.5),
        ["/initial_state/position", "latitude 37.5"],
    ),
    "initial_late": (
        _set("initial_state/t", 0, 12.0),
        ["/initial_state/t", "outside the IMU span"],
    ),
    "initial_without_velocity": (
        _delete("initial_state/velocity_n"),
        ["/initial_state/velocity_n", "missing data set"],
    ),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_file_gives_one_line_data_error(tmp_path: Path, case: str) -> None:
    edit, expected = BAD_FILES[case]
    path = tmp_path / f"{case}.h5"
    write(path, make_info("wgs84"), make_imu(), make_streams("wgs84"))
    with h5py.File(path, "r+") as f:
        edit(f)
    with pytest.raises(DataError) as err:
        open_dataset(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    for piece in expected:
        assert piece in msg, msg


@pytest.mark.parametrize(
    "make_file",
    [
        pytest.param(lambda p, valid: p.write_bytes(valid[: len(valid) // 2]), id="truncated"),
        pytest.param(lambda p, valid: p.write_bytes(b""), id="empty"),
        pytest.param(lambda p, valid: p.write_text("t,wx,wy,wz\n0.0005,1e-6,0,0\n"), id="csv"),
    ],
)
def test_unreadable_file(tmp_path: Path, make_file: Callable[[Path, bytes], Any]) -> None:
    good = tmp_path / "good.h5"
    write(good, make_info("flat"), make_imu())
    bad = tmp_path / "bad.h5"
    make_file(bad, good.read_bytes())
    with pytest.raises(DataError) as err:
        open_dataset(bad)
    assert str(err.value) == f"{bad}: not a readable HDF5 file (truncated?)"


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such file"):
        open_dataset(tmp_path / "nope.h5")


def test_gaps_are_reported_not_raised(tmp_path: Path) -> None:
    imu = make_imu()
    keep = np.ones(N, dtype=bool)
    keep[1000:1004] = False  # four samples lost: a step of five nominal steps
    gappy = ImuChunk(imu.t[keep], imu.dtheta[keep], imu.dv[keep])
    path = tmp_path / "gappy.h5"
    write(path, make_info("flat"), gappy)
    with open_dataset(path) as ds:
        assert ds.gaps == [(1000, imu.t[999], imu.t[1004])]
        assert ds.imu_count == N - 4


def test_gap_at_a_chunk_boundary(tmp_path: Path) -> None:
    n = CHUNK_ROWS + 100
    imu = make_imu(n)
    t = imu.t.copy()
    t[CHUNK_ROWS:] += 0.01  # 20 steps lost exactly between two validation blocks
    path = tmp_path / "gappy.h5"
    write(path, make_info("flat"), ImuChunk(t, imu.dtheta, imu.dv))
    with open_dataset(path) as ds:
        assert ds.gaps == [(CHUNK_ROWS, t[CHUNK_ROWS - 1], t[CHUNK_ROWS])]


def test_closed_reader_and_reused_writer(tmp_path: Path) -> None:
    path = tmp_path / "run.h5"
    writer = DatasetWriter(path, make_info("flat"))
    with writer as w:
        w.append_imu(make_imu())
    with pytest.raises(RuntimeError, match="once"), writer:
        pass
    with open_dataset(path) as ds:
        pass
    with pytest.raises(RuntimeError, match="closed"):
        ds.read_imu()


def test_schema_1_initial_state_reads_as_the_stated_one(tmp_path: Path) -> None:
    """Files of schema 1 stored the initial state as the JSON object /initial."""
    path = tmp_path / "v1.h5"
    info = make_info("wgs84")
    write(path, info, make_imu())
    assert info.initial is not None
    with h5py.File(path, "r+") as f:
        assert f.attrs["schema_version"] == SCHEMA_VERSION == 2
        f.attrs["schema_version"] = np.int64(1)
        del f["initial_state"]
        s = info.initial
        v1 = {"t": s.t, "position": s.position.tolist(), "velocity_n": s.velocity_n.tolist()}
        assert s.q_nb is not None
        v1["q_nb"] = s.q_nb.tolist()
        f.create_dataset("initial", data=json.dumps(v1), dtype=h5py.string_dtype())
    with open_dataset(path) as ds:
        assert ds.info.schema_version == 1
        assert ds.info.initial == dataclasses.replace(s, attitude_sigma=None)
    with h5py.File(path, "r+") as f:
        del f["initial"]
        f.create_dataset("initial", data='{"t": 0.0}', dtype=h5py.string_dtype())
    with pytest.raises(DataError, match=r"/initial: expected t, position, velocity_n and q_nb"):
        open_dataset(path)
    with h5py.File(path, "r+") as f:
        del f["initial"]
        f.create_dataset("initial", data="{}", dtype=h5py.string_dtype())
        f.create_group("initial_state")
    with pytest.raises(DataError, match=r"/initial_state: unknown member"):
        open_dataset(path)
