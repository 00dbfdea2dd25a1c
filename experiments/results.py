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
- ``/covariance/filtered`` and ``/covariance/smoothed``: ``t`` (K,), ``beta``
  (K, 6, 6), ``beta_gyro_bias`` (K, 6, 3), ``gyro_bias`` (K, 3, 3) at every
  epoch (SI); ``/covariance/filtered/final`` (n, n) the full covariance at the
  end; ``/covariance/prior``: ``full`` (n, n), ``beta``, ``beta_gyro_bias``,
  ``gyro_bias`` before the first measurement. Any method fills them
  (:func:`covariance_blocks`);
- ``/linearisation`` (the ESKF): ``t`` (K,), ``Phi``, ``Q``, ``information``
  (K, n, n) and ``P0`` (n, n), the filter's own linear system along the run.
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
    covariance: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    linearisation: dict[str, FloatArray] | None = None

    @property
    def state_names(self) -> list[str]:
        names: list[str] = self.attrs["state_names"]
        return names

    @property
    def frame(self) -> str:
        return str(self.attrs["frame"])


_JSON_ATTRS: Final = (
    "parameters_true",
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
        ]
        groups += [(f"innovations/{k}", v) for k, v in r.innovations.items()]
        groups += [(f"errors/{k}", v) for k, v in r.errors.items()]
        groups += [(f"covariance/{k}", v) for k, v in r.covariance.items()]
        groups.append(("linearisation", r.linearisation))
        for name, cols in groups:
            if cols is None:
                continue
            g = f.require_group(name)
            for k, v in cols.items():
                a = np.asarray(v)
                if a.ndim >= 3:  # per-epoch matrices: mostly structural zeros, compress
                    g.create_dataset(
                        k, data=a, compression="gzip", compression_opts=4, shuffle=True
                    )
                else:
                    g.create_dataset(k, data=a)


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
            cov = {k: group(f"covariance/{k}") or {} for k in f.get("covariance", {})}
            lin = group("linearisation")
            return ResultFile(attrs, nav, epochs, group("smoothed"), inn, err, cov, lin)
        except (KeyError, OSError) as exc:
            raise DataError(f"unreadable result ({exc})", file=p) from None


COVARIANCE_BLOCKS: Final = ("beta", "gyro_bias")
"""The state blocks whose joint covariance a result keeps at every epoch."""


def covariance_blocks(
    state_names: list[str] | tuple[str, ...], P: FloatArray
) -> dict[str, FloatArray]:
    """The ``beta`` and ``gyro_bias`` blocks of covariances, for ``/covariance``.

    Parameters
    ----------
    state_names : sequence of str
        Names of the rows of ``P`` (``beta_xy``, ..., ``gyro_bias_x``, ...); any
        state ordering, any other states (they are left out).
    P : ndarray, shape (..., n, n)
        Covariances in SI units, one per epoch or keyframe (or a single one).

    Returns
    -------
    dict
        ``beta`` (..., 6, 6), ``beta_gyro_bias`` (..., 6, 3), ``gyro_bias``
        (..., 3, 3); empty when the state has no ``beta``.
    """
    names = list(state_names)
    beta = [i for i, s in enumerate(names) if s.startswith("beta_")]
    # the turn-on bias block only (not gyro_bias_gm_*, the Gauss-Markov terms)
    bias = [names.index(f"gyro_bias_{a}") for a in "xyz" if f"gyro_bias_{a}" in names]
    if not beta:
        return {}
    P = np.asarray(P, dtype=float)
    return {
        "beta": P[..., beta, :][..., :, beta],
        "beta_gyro_bias": P[..., beta, :][..., :, bias],
        "gyro_bias": P[..., bias, :][..., :, bias],
    }
