"""``flexobs batch``: a good file, a truncated file and one whose estimate fails.

Two failures recorded with one-line reasons, one result file, exit status 1,
and the same ``batch.csv`` on one and on two workers and after ``--resume``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from flexobs.experiments.cli import main
from flexobs.experiments.results import read_result


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("batch") / "logs"
    d.mkdir()
    good = d / "good.h5"
    rate = ["--set", "imu.rate_hz=500"]
    assert main(["simulate", "shaker-sine-dwell", "--duration", "8", *rate, "-o", str(good)]) == 0
    data = good.read_bytes()
    (d / "truncated.h5").write_bytes(data[: len(data) // 2])
    # three IMU samples: fewer than one navigation interval (5 at 100 Hz)
    short = d / "short.h5"
    assert (
        main(["simulate", "shaker-sine-dwell", "--duration", "0.006", *rate, "-o", str(short)]) == 0
    )
    return d


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_batch_records_failures_and_goes_on(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out1 = tmp_path / "one"
    assert main(["batch", str(folder), "-o", str(out1), "--workers", "1", "--smooth"]) == 1
    capsys.readouterr()
    rows = _rows(out1 / "batch.csv")
    assert [Path(r["file"]).name for r in rows] == ["good.h5", "short.h5", "truncated.h5"]
    assert [r["status"] for r in rows] == ["ok", "failed", "failed"]
    assert rows[0]["reason"] == "" and float(rows[0]["beta_xy_sigma"]) > 0
    assert float(rows[0]["rms_residual_attitude"]) > 0
    for r in rows[1:]:
        assert r["reason"] and "\n" not in r["reason"] and r["beta_xy"] == ""
    assert "fewer IMU samples than one navigation interval" in rows[1]["reason"]
    assert "truncated.h5" in rows[2]["reason"]
    assert sorted(p.name for p in (out1 / "results").iterdir()) == ["good.h5"]
    assert read_result(out1 / "results" / "good.h5").attrs["status"] == "ok"
    s = json.loads((out1 / "summary.json").read_text())
    assert (s["files"], s["ok"], s["failed"]) == (3, 1, 2)
    assert set(s["seconds"]) == {r["file"] for r in rows}
    # the same table on two workers, and after a resume that has nothing left to do
    out2 = tmp_path / "two"
    assert (
        main(
            [
                "batch",
                *(str(p) for p in sorted(folder.iterdir())),
                "-o",
                str(out2),
                "--workers",
                "2",
                "--smooth",
            ]
        )
        == 1
    )
    assert (out2 / "batch.csv").read_bytes() == (out1 / "batch.csv").read_bytes()
    (out2 / "batch.csv").unlink()
    assert main(["batch", str(folder), "-o", str(out2), "--resume", "--smooth"]) == 1
    assert (out2 / "batch.csv").read_bytes() == (out1 / "batch.csv").read_bytes()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--method", "gtsam"], "--method: unknown method 'gtsam'"),
        (["--set", "filter.nav_rate_hz=-1"], "--set filter.nav_rate_hz:"),
        (["--workers", "0"], "--workers: must be at least 1"),
    ],
)
def test_bad_options_end_in_one_line(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], expected: str
) -> None:
    out = tmp_path / "out"
    assert main(["batch", str(folder), "-o", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
    assert not out.exists()


def test_missing_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["batch", str(tmp_path / "nope.h5"), "-o", str(tmp_path / "out")]) == 2
    assert "nope.h5: no such file or folder" in capsys.readouterr().err
