"""Rotation kernels, evaluations per second on one core, against scipy and plain numpy."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks.common import Figure, median_seconds
from flexobs.models import rotations as rot

N = 1_000_000
N_LOOP = 20_000


def _rotvec_rate_with_numpy_cross(phi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Eq. (8) written the textbook way, with numpy.cross and masked coefficients."""
    angle = np.linalg.norm(phi, axis=-1)
    c = rot.bortz_coefficient(angle)[:, None]
    pxw = np.cross(phi, w)
    return w + 0.5 * pxw + c * np.cross(phi, pxw)


def run() -> list[Figure]:
    rng = np.random.default_rng(20261213)
    phi = rng.normal(size=(N, 3)) * 1e-3  # increment-sized rotation vectors
    w = rng.normal(size=(N, 3))
    a = Rotation.from_rotvec(phi)
    qa, qb = a.as_quat(), Rotation.from_rotvec(w * 1e-3).as_quat()
    out = []

    t_eq8 = median_seconds(lambda: rot.rotvec_rate(phi, w))
    t_eq8_base = median_seconds(lambda: _rotvec_rate_with_numpy_cross(phi, w))
    out.append(
        Figure(
            "eq. (8) rotation-vector rate, rotvec_rate",
            N / t_eq8,
            "evals/s",
            "numpy.cross form",
            t_eq8_base / t_eq8,
            "target >= 5,000,000/s",
        )
    )
    t_eq9 = median_seconds(lambda: rot.body_rate(phi, w))
    out.append(Figure("eq. (9) body rate, body_rate", N / t_eq9, "evals/s"))

    t_dcm = median_seconds(lambda: rot.rotvec_to_dcm(phi))
    t_dcm_sp = median_seconds(lambda: Rotation.from_rotvec(phi).as_matrix())
    out.append(
        Figure("eq. (7) rotvec_to_dcm", N / t_dcm, "evals/s", "scipy Rotation", t_dcm_sp / t_dcm)
    )
    t_q = median_seconds(lambda: rot.rotvec_to_quat(phi))
    t_q_sp = median_seconds(lambda: Rotation.from_rotvec(phi).as_quat())
    out.append(Figure("rotvec_to_quat", N / t_q, "evals/s", "scipy Rotation", t_q_sp / t_q))
    t_m = median_seconds(lambda: rot.quat_multiply(qa, qb))
    ra, rb = Rotation.from_quat(qa), Rotation.from_quat(qb)
    t_m_sp = median_seconds(lambda: (ra * rb).as_quat())
    out.append(Figure("quat_multiply", N / t_m, "evals/s", "scipy Rotation", t_m_sp / t_m))

    t_cp = median_seconds(lambda: rot.quat_cumprod(qa), repeats=3)
    small = qa[:N_LOOP]

    def loop() -> None:
        acc = small[0]
        for q in small[1:]:
            acc = rot.quat_multiply(acc, q)

    t_loop = median_seconds(loop, repeats=3) * (N / N_LOOP)
    out.append(
        Figure(
            "quat_cumprod (attitude update chain)",
            N / t_cp,
            "updates/s",
            "per-sample Python loop",
            t_loop / t_cp,
        )
    )
    return out
