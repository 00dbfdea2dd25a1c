"""Estimation result files: one HDF5 file per run, written atomically.

Layout (``docs/estimation.md``):

- root attributes: ``kind = "flexobs-estimate"``, ``result_schema_version``,
  ``flexobs_version``, ``method``, ``status`` and ``reason``, ``frame``,
  ``initialization``, ``state_names`` / ``state_units`` (JSON), ``counts``
  (JSON), ``config`` (JSON), ``dataset`` (JSON: path, scenario, seed, version,
  samples), ``truth_parameters`` (JSON, where the data set states them);
- ``/nav``: ``t``, ``position``, ``velocity_n``, ``q_nb``, ``sigma`` (attitude
  rad, velocity m/s, position m) at the navigation rate;
- ``/epochs``: ``t``, ``dx`` (error-state estimate applied), ``params``
  (sensor estimates, SI), ``sigma`` (all states, SI);
- ``/smoothed`` (with ``--smooth``): ``t``, ``position``, ``velocity_n``,
  ``q_nb``, ``params``, ``sigma``;
- ``/innovations/<stream>``: ``t``, ``residual``, ``sigma``, ``nis``, ``accepted``;
- ``/errors/nav`` and ``/errors/smoothed`` (when the data set has truth):
  ``t``, ``attitude`` (rad), ``velocity`` (m/s), ``position`` (m), truth minus estimate;
- ``/covariance``: ``final`` (n, n), the filter's posterior covariance of the whole error
  state at its last epoch, SI (absent in files written before it was added).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import h5py
import numpy as np
from numpy.typing import NDArray

from flexobs import __version__
from flexobs.atomic import atomic_path
from flexobs.errors import DataError

FloatArray = NDArray[np.float64]

KIND: Final = "flexobs-estimate"
RESULT_SCHEMA_VERSION: Final = 1


@dataclass
class ResultFile:
    """An estimation result in memory (what :func:`read_result` returns)."""

    attrs: dict[str, Any]
    nav: dict[str, FloatArray]
    epochs: dict[str, FloatArray]
    smoothed: dict[str, FloatArray] | None = None
    innovations: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    errors: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    covariance: dict[str, FloatArray] = field(default_factory=dict)

    @property
    def state_names(self) -> list[str]:
        names: list[str] = self.attrs["state_names"]
        return names

    @property
    def frame(self) -> str:
        return str(self.attrs["frame"])


_JSON_ATTRS: Final = (
    "state_names",
    "state_units",
    "state_scale",
    "counts",
    "config",
    "dataset",
    "truth_parameters",
    "metrics",
)


def write_result(path: str | os.PathLike[str], r: ResultFile) -> None:
    """Write ``r`` to ``path`` atomically (temporary file beside it, then rename)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for k, v in r.attrs.items():
            f.attrs[k] = json.dumps(v) if k in _JSON_ATTRS else v
        f.attrs["kind"] = KIND
        f.attrs["result_schema_version"] = RESULT_SCHEMA_VERSION
        f.attrs["flexobs_version"] = __version__
        groups: list[tuple[str, dict[str, FloatArray] | None]] = [
            ("nav", r.nav),
            ("epochs", r.epochs),
            ("smoothed", r.smoothed),
            ("covariance", r.covariance or None),
        ]
        groups += [(f"innovations/{k}", v) for k, v in r.innovations.items()]
        groups += [(f"errors/{k}", v) for k, v in r.errors.items()]
        for name, cols in groups:
            if cols is None:
                continue
            g = f.require_group(name)
            for k, v in cols.items():
                g.create_dataset(k, data=np.asarray(v))


def is_result(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an HDF5 estimation result (not a data set)."""
    try:
        with h5py.File(path, "r") as f:
            return bool(f.attrs.get("kind") == KIND)
    except OSError:
        return False


def read_result(path: str | os.PathLike[str]) -> ResultFile:
    """Read a result file; problems end in one :class:`DataError` naming the file."""
    p = Path(path)
    if not p.is_file():
        raise DataError("no such file", file=p)
    try:
        f = h5py.File(p, "r")
    except OSError:
        raise DataError("not a readable HDF5 file (truncated?)", file=p) from None
    with f:
        if f.attrs.get("kind") != KIND:
            raise DataError("not a flexobs estimation result", file=p, field="/@kind")
        version = int(f.attrs.get("result_schema_version", 0))
        if version > RESULT_SCHEMA_VERSION:
            raise DataError(
                f"result schema version {version} is newer than this flexobs reads "
                f"({RESULT_SCHEMA_VERSION})",
                file=p,
                field="/@result_schema_version",
            )
        attrs: dict[str, Any] = {}
        for k, v in f.attrs.items():
            attrs[k] = (
                json.loads(v) if k in _JSON_ATTRS else (v.item() if hasattr(v, "item") else v)
            )

        def group(name: str) -> dict[str, FloatArray] | None:
            if name not in f:
                return None
            return {k: f[name][k][...] for k in f[name]}

        try:
            nav, epochs = group("nav"), group("epochs")
            if nav is None or epochs is None:
                raise DataError("missing /nav or /epochs", file=p)
            inn = {k: group(f"innovations/{k}") or {} for k in f.get("innovations", {})}
            err = {k: group(f"errors/{k}") or {} for k in f.get("errors", {})}
            cov = group("covariance") or {}
            return ResultFile(attrs, nav, epochs, group("smoothed"), inn, err, cov)
        except (KeyError, OSError) as exc:
            raise DataError(f"unreadable result ({exc})", file=p) from None
