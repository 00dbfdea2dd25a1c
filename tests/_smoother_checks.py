"""A smoother run against ESKF + RTS on the same data, shared by the smoother tests."""

from __future__ import annotations

import numpy as np

from flexobs.estimators.eskf import EskfResult


def assert_agrees_with_rts(
    e: EskfResult, g: EskfResult, blocks: tuple[str, ...], attitude_in_sigma: float
) -> None:
    """``g`` (the smoother, with its initial keyframe) against the RTS solution of ``e``.

    Each block's estimates within 0.2 of the smaller sigma and sigmas within
    10% at every epoch; the attitudes within ``attitude_in_sigma`` of the RTS
    attitude sigma (its norm).
    """
    assert e.smoothed is not None and g.smoothed is not None
    # the same epochs; the smoother also has the initial one
    np.testing.assert_allclose(g.epoch_t[1:], e.epoch_t)
    L = e.layout
    for block in blocks:
        sl = L.slice(block)
        p = slice(sl.start - 9, sl.stop - 9)
        s_e, s_g = e.smoothed["sigma"][:, sl], g.epoch_sigma[1:, sl]
        d = np.abs(g.epoch_params[1:, p] - e.smoothed["params"][:, p])
        assert np.all(d <= 0.2 * np.minimum(s_e, s_g)), block
        np.testing.assert_allclose(s_g, s_e, rtol=0.10, err_msg=block)
    dq = np.abs(np.sum(e.smoothed["q_nb"] * g.smoothed["q_nb"][1:], axis=1))
    angle = 2.0 * np.arccos(np.clip(dq, -1.0, 1.0))
    sigma = np.linalg.norm(e.smoothed["sigma"][:, 0:3], axis=1)
    assert np.all(angle <= attitude_in_sigma * sigma)
