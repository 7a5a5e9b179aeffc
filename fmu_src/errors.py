"""Tracking errors, eq. (2), shared by the offline design (e(0)) and the run-time law (every step)."""

from __future__ import annotations

import math


def tracking_errors(pose, ref, wrap: bool) -> tuple[float, float, float]:
    """e = (e1, e2, e3) of eq. (2) from the pose (x, y, theta) and the reference (x_d, y_d, theta_d, ...);
    with ``wrap`` the heading error is wrapped to (-pi, pi]."""
    x, y, th = pose
    e1 = ref[2] - th
    if wrap:
        e1 = math.remainder(e1, 2.0 * math.pi)
    c, s = math.cos(th), math.sin(th)
    dx, dy = ref[0] - x, ref[1] - y
    return (e1, c * dx + s * dy, c * dy - s * dx)
