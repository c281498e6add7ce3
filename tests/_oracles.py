"""Peer Kalman filters as oracles for the state-space tests, on given matrices.

``x[k+1] = A x[k] + w``, ``Var w = Q``; ``y[k] = H x[k] + v``, ``Var v = r``; ``x[0] ~ N(0, P0)``.
statsmodels' MLEModel (its exact likelihood) and filterpy's KalmanFilter (per-step
log-likelihoods summed; a NaN sample is a prediction without an update).
"""

from __future__ import annotations

import numpy as np


def statsmodels_model(y, A, H, Q, r, P0=None):
    """An MLEModel with these matrices; known initial state N(0, P0) when P0 is given (else
    the caller sets ``mod.ssm.initialization``)."""
    from statsmodels.tsa.statespace.mlemodel import MLEModel

    s = A.shape[0]
    mod = MLEModel(y, k_states=s)
    mod.ssm["design"] = H[None, :]
    mod.ssm["transition"] = A
    mod.ssm["selection"] = np.eye(s)
    mod.ssm["state_cov"] = Q
    mod.ssm["obs_cov"] = np.array([[float(r)]])
    if P0 is not None:
        mod.ssm.initialize_known(np.zeros(s), P0)
    return mod


def filterpy_loglik(y, A, H, Q, r, P0) -> float:
    """Sum of filterpy's per-step log-likelihoods over the present samples of `y`."""
    from filterpy.kalman import KalmanFilter

    s = A.shape[0]
    kf = KalmanFilter(dim_x=s, dim_z=1)
    kf.F, kf.H, kf.Q, kf.R = A, H[None, :], Q, np.array([[float(r)]])
    kf.x, kf.P = np.zeros((s, 1)), P0.copy()
    total = 0.0
    for yk in y:
        if not np.isnan(yk):
            kf.update(np.array([[yk]]))
            total += kf.log_likelihood
        kf.predict()
    return total
