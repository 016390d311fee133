"""The agents' targets p* and the formation error of eq. (obj2): evaluation, never a controller's input."""

from __future__ import annotations

import numpy as np

from .formation import FollowerMatrix
from .maneuver import Schedule, leader_targets, to_derivatives

__all__ = ["desired_positions", "formation_error", "formation_error_final"]


def formation_error(fm: FollowerMatrix, states: np.ndarray) -> np.ndarray:
    """Residual of eq. (obj2): ||x_f + (Omega_ff^-1 Omega_fl (x) I_3m) x_l|| per time.

    ``states``: (..., n, m, 3) in the original agent order (pass ``states[..., :1, :]`` for
    positions only).
    """
    xl = states[..., list(fm.leaders), :, :]
    xf = states[..., list(fm.followers), :, :]
    res = xf + np.einsum("fl,...lmd->...fmd", fm.sigma_matrix, xl)
    return np.sqrt(np.sum(res**2, axis=(-3, -2, -1)))


def formation_error_final(fm: FollowerMatrix, states: np.ndarray) -> float:
    """The metric ``formation_error_final``: eq. (obj2) on the agents' positions at the last
    sample, ||p_f + (Omega_ff^-1 Omega_fl (x) I_3) p_l|| (paper units). ``states`` (T, n, m, 3),
    the planner's agents; physics and planner-only runs both report this."""
    return float(formation_error(fm, np.asarray(states)[-1:, :, :1])[0])


def desired_positions(fm: FollowerMatrix, schedule: Schedule, t: np.ndarray, order: int = 0) -> np.ndarray:
    """p* of every agent (order+1, T, n, 3) as derivatives, original order (evaluation only).

    The followers' part uses g_f = -(Omega_ff^-1 Omega_fl (x) I) g_l; this is the ground truth
    the followers converge to, never an input of their controllers.
    """
    msg = schedule.broadcast(t, order)
    g_f = -np.einsum("fl,ktld->ktfd", fm.sigma_matrix, msg.shape)
    g = np.zeros(msg.shape.shape[:2] + (fm.n, 3))
    g[:, :, list(fm.leaders)] = msg.shape
    g[:, :, list(fm.followers)] = g_f
    return to_derivatives(leader_targets(msg, g))
