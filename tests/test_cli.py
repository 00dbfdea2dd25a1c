"""The command line: JSON contract, help and version everywhere, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import flexobs
from flexobs.experiments.cli import COMMANDS, EXIT_BROKEN_PIPE, build_parser, main

HEAVY = ("numpy", "scipy", "numba", "filterpy", "h5py", "matplotlib", "pydantic", "gtsam", "tqdm")
"""Libraries that ``flexobs --help`` and ``--version`` do not need."""


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flexobs", *args], capture_output=True, text=True, timeout=300
    )


def test_paper_json_contract() -> None:
    proc = _run("paper", "--json")
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)  # stdout holds the JSON and nothing else
    assert [r["case"] for r in rows] == [
        "sensor-level",
        "system-level-constant",
        "system-level-sinusoidal",
    ]
    for r in rows:
        assert set(r) == {
            "case",
            "axis",
            "paper_deg_per_hr",
            "formula_deg_per_hr",
            "simulated_deg_per_hr",
            "note",
        }
        assert abs(r["simulated_deg_per_hr"] / r["formula_deg_per_hr"] - 1) < 0.01


def test_paper_table_and_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["paper", "--case", "system-level-sinusoidal", "--sinusoid-phase-deg", "90"]) == 0
    out = capsys.readouterr().out
    assert "system-level-sinusoidal" in out and "sensor-level" not in out
    assert "inputs differ" in out


def test_version_and_help_on_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    commands = list(parser._subparsers._group_actions[0].choices)  # type: ignore[union-attr]
    for argv in ([], *([c] for c in commands)):
        for flag in ("--help", "--version"):
            with pytest.raises(SystemExit) as exc:
                main([*argv, flag])
            assert exc.value.code == 0
    assert flexobs.__version__ in capsys.readouterr().out


def _summaries(parser: object) -> dict[str, str]:
    sub = parser._subparsers._group_actions[0]  # type: ignore[attr-defined]
    return {a.dest: a.help for a in sub._choices_actions}


def test_command_summaries_are_those_of_the_command_modules() -> None:
    full = _summaries(build_parser())
    assert list(full) == list(COMMANDS)
    assert _summaries(build_parser([])) == full
    assert full == {name: c.help for name, c in COMMANDS.items()}


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["info", "--version"]])
def test_help_and_version_import_no_numerical_library(argv: list[str]) -> None:
    """Only the command named is imported: ``--help`` and ``--version`` load no numerics."""
    code = (
        "import contextlib, io, json, sys\n"
        "from flexobs.experiments.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        f"        main({argv!r})\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    loaded = set(json.loads(proc.stdout))
    top = {m.split(".")[0] for m in loaded}
    if argv[0] == "info":  # its module reads HDF5 files
        assert "flexobs.experiments.commands.inspect" in loaded
        assert not {"numba", "filterpy", "gtsam", "matplotlib"} & top
        assert not any(m.startswith("flexobs.estimators") for m in loaded)
    else:
        assert not set(HEAVY) & top
        assert not [m for m in loaded if m.startswith("flexobs.experiments.commands.")]
        assert not [
            m
            for m in loaded
            if m.split(".")[:2]
            in (["flexobs", "estimators"], ["flexobs", "datasets"], ["flexobs", "models"])
        ]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["nonsense"], "invalid choice"),
        (["paper", "--bogus"], "unrecognized arguments"),
        (["paper", "--sinusoid-accel-g", "lots"], "invalid float value"),
        (["paper", "--sinusoid-accel-g", "-3"], "--sinusoid-accel-g"),
        (["paper", "--sensor-dither-hz", "nan"], "finite"),
        (["paper", "--constant-accel-axis", "w"], "invalid choice"),
        (["paper", "--samples-per-period", "6"], "multiple of 4"),
        (
            ["paper", "--constant-coning-drift-deg-per-hr", "90000", "--constant-coning-hz", "0.1"],
            "cone angle",
        ),
    ],
)
def test_user_mistakes_give_one_line_and_status_2(argv: list[str], needle: str) -> None:
    proc = _run(*argv)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexobs"), proc.stderr
    assert "error:" in lines[0] and needle in lines[0]
    assert "Traceback" not in proc.stderr


def test_no_command_is_a_usage_error() -> None:
    proc = _run()
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_unwritable_output_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = _run("demo", "--quick", "--out", str(blocker / "out"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(blocker) in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "argv",
    [["paper", "--json"], ["scenarios"], ["scenarios", "--show", "flight-vibration"]],
)
def test_a_closed_stdout_ends_quietly(argv: list[str]) -> None:
    """The reader of stdout is gone before the first write (as ``| head -c 1`` can be)."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "flexobs", *argv],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=300,
        )
    finally:
        os.close(write_end)
    assert proc.stderr == ""  # no traceback, no "Exception ignored"
    assert proc.returncode == EXIT_BROKEN_PIPE == 141  # as a shell reports SIGPIPE


def test_output_to_a_folder_is_one_line(tmp_path: Path) -> None:
    proc = _run("simulate", "paper-system-sinusoidal", "--duration", "0.01", "-o", str(tmp_path))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr == f"flexobs: error: {tmp_path}: is a folder; give a file name\n"
    assert list(tmp_path.iterdir()) == []  # no temporary left either


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "paper-system-sinusoidal", "--duration", "0.01", "-o", "{out}/x.h5"],
        ["scenarios"],  # writes nothing: unaffected
    ],
)
def test_a_read_only_output_folder_is_one_line(
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Creating a file in the folder is refused (stood in for: permissions do not bind root)."""
    import tempfile

    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    code = main([a.format(out=tmp_path) for a in argv])
    err = capsys.readouterr().err
    if argv[0] == "scenarios":
        assert code == 0 and err == ""
    else:
        assert code == 2 and err == f"flexobs: error: {tmp_path}/x.h5: Permission denied\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "{binary}", "-o", "{tmp}/x.h5"],
        ["estimate", "{tmp}/missing.h5", "--config", "{binary}", "-o", "{tmp}/r.h5"],
    ],
)
def test_a_binary_file_given_as_toml_is_one_line(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    binary = tmp_path / "run.h5"
    binary.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)))
    code = main([a.format(binary=binary, tmp=tmp_path) for a in argv])
    err = capsys.readouterr().err
    assert code == 2
    assert err == f"flexobs: error: {binary}: not UTF-8 text (byte 0): not a TOML file\n"
