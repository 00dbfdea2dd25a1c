r"""The filter's sensor states in the smoother: effective biases and one static vector.

Every sensor error of the filter's model (:mod:`flexobs.estimators.compensation`)
that is not a bias acts on the compensated increments linearly in the sensed
ones: after compensation with fixed estimates, navigation step ``s`` carries
the excess rotation ``Mg_s S`` and velocity ``Ma_s S`` (to first order), with
``S`` the corrections of the constant parameters and (rad, m/s per unit)

- ``beta_ij``: ``Mg_s[j] = Phi_i`` (the rectified products);
- gyro scale factor ``c``: ``Mg_s[c] = phi_c``; gyro misalignment
  ``M[j, i]``: ``Mg_s[j] = phi_i``; gyro g-sensitivity ``G[j, i]``:
  ``Mg_s[j] = u_i``;
- accelerometer scale factor ``c``: ``Ma_s[c] = u_c``; accelerometer
  misalignment ``M[j, i]``: ``Ma_s[j] = u_i``; accelerometer ``K2`` and
  cross-coupling ``c``: ``Ma_s[c]`` the step's rectification regressor (the
  integral of ``f_c^2``, of ``f_c f_p``),

where ``u = dv_b - phi x dv_b / 2`` is the sum of the step's velocity samples
in their own axes (the filter's regressor); the accelerometer rows are taken to
the step's starting axes with ``J_l(phi_s)``, as the filter does. Over a
keyframe interval these act as an extra bias ``G S`` of the IMU factor
(``docs/estimation.md``, the smoother's graph): the gyro rows match the
first-order effect on the interval's rotation (as the flexure gain of
:mod:`flexobs.estimators.smoother.graph`), the accelerometer rows the effect on
its velocity,

.. math::
    g = -D_\omega^{-1} \Delta R^T \sum_s W_s Mg_s, \qquad
    a = -D_a^{-1} C_0 \sum_s \Delta R_{s} Ma_s

(``Delta R_s`` the preintegrated rotation before step ``s``, ``D_a`` the
derivative of GTSAM's predicted velocity by the accelerometer bias).

The *effective* bias ``B_k`` that the IMU factor of interval ``k`` uses is then
``B_k = x_k + G_k S`` with ``x_k`` the bias's moving part: the bias itself
(a random walk, or a constant) when the filter carries it as one block, its
first-order Gauss-Markov part when it carries ``*_bias_gm``; then the turn-on
constant is a component of ``S`` and ``G_k`` holds an identity for it. The
moving part obeys ``x_(k+1) = A x_k + w`` (``A = exp(-dt/tau)`` for a
Gauss-Markov part, 1 for a random walk), a linear relation between ``B_k``,
``B_(k+1)`` and ``S``: three keys, one ``JacobianFactor``.
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import NDArray

from flexobs.estimators.config import FilterModel
from flexobs.estimators.smoother.graph import flexure_rows, right_jacobian
from flexobs.estimators.state import OFF_DIAGONAL, StateLayout

FloatArray = NDArray[np.float64]

GYRO_LINEAR = ("beta", "gyro_scale_factor", "gyro_misalignment", "gyro_g_sensitivity")
"""Constant blocks that act on the gyro increments."""
ACCEL_LINEAR = (
    "accel_scale_factor",
    "accel_misalignment",
    "accel_g2_sensitivity",
    "accel_cross_coupling",
)
"""Constant blocks that act on the accelerometer increments."""


class SensorMap:
    """Where each sensor state of a layout sits among ``B`` (GTSAM ``[acc; gyro]``) and ``S``.

    Parameters
    ----------
    model : FilterModel
        The filter's model (layout, priors, driving noise, correlation times).
    fixed : ndarray, shape (layout.sensor_size,)
        The fixed sensor estimates the increments were compensated with.

    Attributes
    ----------
    static : ndarray of int, shape (p,)
        Sensor-state index (into the sensor part of the state) of each
        component of ``S``, in state order.
    moving : ndarray of int, shape (6,)
        Sensor-state index of each component of ``x`` (accelerometer x, y, z,
        gyro x, y, z).
    constant_of : dict
        Component of ``x`` -> column of ``S`` of its turn-on constant (Gauss-Markov).
    tau : ndarray, shape (6,)
        Correlation time of each component of ``x``, s (inf: random walk).
    """

    def __init__(self, model: FilterModel, fixed: FloatArray) -> None:
        L: StateLayout = model.layout
        self.layout = L
        off = L.sensors.start
        gm = {t: L.has(f"{t}_bias_gm") for t in ("accel", "gyro")}
        moving: list[int] = []
        for t in ("accel", "gyro"):
            sl = L.slice(f"{t}_bias_gm" if gm[t] else f"{t}_bias")
            moving += list(range(sl.start - off, sl.stop - off))
        self.moving = np.array(moving, dtype=int)
        static: list[int] = []
        for b in L.sensor_blocks:
            if b.name in ("accel_bias", "gyro_bias"):
                if gm[b.name.split("_")[0]]:
                    static += list(range(L.slice(b.name).start - off, L.slice(b.name).stop - off))
            elif not b.name.endswith("_bias_gm"):
                static += list(range(L.slice(b.name).start - off, L.slice(b.name).stop - off))
        self.static = np.array(static, dtype=int)
        self.p = int(self.static.size)
        col = {int(s): c for c, s in enumerate(self.static)}
        self.constant_of: dict[int, int] = {}
        for c, t in enumerate(("accel",) * 3 + ("gyro",) * 3):
            if gm[t]:
                self.constant_of[c] = col[L.slice(f"{t}_bias").start - off + c % 3]
        self._col = col
        prior = np.asarray(model.prior_sigma, dtype=float)
        q = np.asarray(model.random_walk, dtype=float)
        self.tau = np.asarray(model.correlation_time, dtype=float)[self.moving]
        self.sigma_moving = prior[self.moving]
        self.q_moving = q[self.moving]
        self.sigma_static = prior[self.static]
        self.fixed_moving = np.asarray(fixed, dtype=float)[self.moving]

    def columns(self, block: str) -> NDArray[np.int_]:
        """Columns of ``S`` of a block (empty when it is not there)."""
        if not self.layout.has(block):
            return np.zeros(0, dtype=int)
        sl = self.layout.slice(block)
        off = self.layout.sensors.start
        return np.array([self._col[i - off] for i in range(sl.start, sl.stop)], dtype=int)

    # --- per-step rows and per-interval gains ------------------------------------------------
    def rows(
        self,
        phi: FloatArray,
        dv: FloatArray,
        regressor: FloatArray,
        rectification: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """``Mg_s`` and ``Ma_s`` of each step (module docstring), shapes (m, 3, p) each.

        ``rectification`` (m, 6): the accelerometers' rectification regressors
        (:class:`~flexobs.estimators.problem.Intervals`); None: zero."""
        m, p = phi.shape[0], self.p
        Mg, Ma = np.zeros((m, 3, p)), np.zeros((m, 3, p))
        u = dv - 0.5 * np.cross(phi, dv)
        c = self.columns("beta")
        if c.size:
            Mg[:, :, c] = flexure_rows(regressor)
        for name, M, x in (("gyro_scale_factor", Mg, phi), ("accel_scale_factor", Ma, u)):
            for a, col in enumerate(self.columns(name)):
                M[:, a, col] = x[:, a]
        for name, M, x in (("gyro_misalignment", Mg, phi), ("accel_misalignment", Ma, u)):
            if self.layout.has(name):
                for (j, i), col in zip(OFF_DIAGONAL, self.columns(name), strict=True):
                    M[:, j, col] = x[:, i]
        rect = np.zeros((m, 6)) if rectification is None else rectification
        for name, first in (("accel_g2_sensitivity", 0), ("accel_cross_coupling", 3)):
            for a, col in enumerate(self.columns(name)):
                Ma[:, a, col] = rect[:, first + a]
        c = self.columns("gyro_g_sensitivity")
        if c.size:
            for j in range(3):
                for i in range(3):
                    Mg[:, j, c[3 * j + i]] = u[:, i]
        # each velocity sample's error in its own axes, summed as the body turns: J_l(phi) to
        # first order, in the step's starting axes where the increment dv_b is
        Ma = np.transpose(right_jacobian(phi), (0, 2, 1)) @ Ma
        return Mg, Ma

    def gain(
        self,
        phi: FloatArray,
        dv: FloatArray,
        regressor: FloatArray,
        pim: gtsam.PreintegratedImuMeasurements,
        start: gtsam.NavState,
        beta_gain: FloatArray | None = None,
        rectification: FloatArray | None = None,
    ) -> FloatArray:
        """``G`` of one interval: effective bias (GTSAM order) per unit of ``S``, (6, p).

        ``beta_gain`` (3, 6), where given, is the flexure gain already computed
        for the interval (:func:`~flexobs.estimators.smoother.graph.flexure_gain`,
        the same formula) and is used for the beta columns.
        """
        G = np.zeros((6, self.p))
        for row, col in self.constant_of.items():
            G[row, col] = 1.0
        cb = self.columns("beta")
        others = [b for b in GYRO_LINEAR[1:] + ACCEL_LINEAR if self.layout.has(b)]
        if beta_gain is not None and cb.size:
            G[3:6, cb] = beta_gain
        if not others and (beta_gain is not None or not cb.size):
            return G
        Mg, Ma = self.rows(phi, dv, regressor, rectification)
        cum = np.empty((phi.shape[0], 3, 3))
        R = gtsam.Rot3()
        for s_, ph in enumerate(phi):
            R = R.compose(gtsam.Rot3.Expmap(ph))
            cum[s_] = R.matrix()
        Jr = right_jacobian(phi)
        D_w, D_a = bias_jacobians(pim, start)
        if any(self.layout.has(b) for b in GYRO_LINEAR):
            W = cum @ Jr
            effect = cum[-1].T @ np.einsum("sab,sbc->ac", W, Mg)
            G[3:6] += -np.linalg.solve(D_w, effect)
        if any(self.layout.has(b) for b in ACCEL_LINEAR):
            before = np.concatenate([np.eye(3)[None], cum[:-1]])
            effect = start.attitude().matrix() @ np.einsum("sab,sbc->ac", before, Ma)
            G[0:3] += -np.linalg.solve(D_a, effect)
        if beta_gain is not None and cb.size:
            G[3:6, cb] = beta_gain  # the same formula, on the frame-corrected increments
        return G

    # --- the bias factors --------------------------------------------------------------------
    def transition(self, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``A``, the driving 1-sigma and the constant term of ``x_(k+1) = A x_k + w`` over ``dt``.

        The constant term ``-(1 - A) x_fixed`` makes the Gauss-Markov relation
        hold for the whole part (fixed estimate plus correction). A random walk
        of zero PSD (a constant) gets a driving sigma far below its prior
        instead of none.
        """
        a = np.where(
            np.isfinite(self.tau), np.exp(-dt / np.where(self.tau > 0, self.tau, 1.0)), 1.0
        )
        gm = np.isfinite(self.tau)
        sig = np.where(
            gm,
            self.sigma_moving * np.sqrt(np.maximum(1.0 - a * a, 0.0)),
            np.sqrt(self.q_moving * dt),
        )
        sig = np.maximum(sig, 1e-6 * self.sigma_moving)
        return a, sig, -(1.0 - a) * self.fixed_moving

    def sensor_jacobian(self, G: FloatArray) -> FloatArray:
        """Sensor states from the tangent ``[B; S]``: ``(layout.sensor_size, 6 + p)``."""
        ns = self.layout.sensor_size
        J = np.zeros((ns, 6 + self.p))
        J[self.moving, np.arange(6)] = 1.0
        J[self.moving, 6:] = -G
        J[self.static, 6 + np.arange(self.p)] = 1.0
        return J

    def split(self, r: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The moving part (GTSAM order) and ``S`` of a sensor-state vector, (6,), (p,)."""
        return r[self.moving], r[self.static]

    def join(self, x: FloatArray, S: FloatArray) -> FloatArray:
        """The sensor-state vector of a moving part and ``S``, (layout.sensor_size,)."""
        out = np.zeros(self.layout.sensor_size)
        out[self.moving] = x
        out[self.static] = S
        return out


def bias_jacobians(
    pim: gtsam.PreintegratedImuMeasurements, start: gtsam.NavState
) -> tuple[FloatArray, FloatArray]:
    """Derivatives of GTSAM's prediction by the biases (central differences), (3, 3) each.

    The first is the predicted attitude (right perturbation) by the gyro bias,
    the second the predicted velocity (navigation axes) by the accelerometer
    bias. The prediction is linear in the bias (GTSAM's first-order bias
    correction), so the differences are exact to rounding.
    """
    z = np.zeros(3)
    base = pim.predict(start, gtsam.imuBias.ConstantBias())
    R0 = base.attitude()
    d = 1e-7
    D_w, D_a = np.empty((3, 3)), np.empty((3, 3))
    for a in range(3):
        e = np.zeros(3)
        e[a] = d
        plus = R0.between(pim.predict(start, gtsam.imuBias.ConstantBias(z, e)).attitude())
        minus = R0.between(pim.predict(start, gtsam.imuBias.ConstantBias(z, -e)).attitude())
        D_w[:, a] = (gtsam.Rot3.Logmap(plus) - gtsam.Rot3.Logmap(minus)) / (2 * d)
        vp = pim.predict(start, gtsam.imuBias.ConstantBias(e, z)).velocity()
        vm = pim.predict(start, gtsam.imuBias.ConstantBias(-e, z)).velocity()
        D_a[:, a] = (np.asarray(vp) - np.asarray(vm)) / (2 * d)
    return D_w, D_a
