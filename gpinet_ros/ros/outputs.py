"""Small output builders of the node: odometry covariance and twist, /diagnostics status."""

from __future__ import annotations

from typing import Any, Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
import numpy as np

LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR}


def step_covariance(num_inliers: int, inlier_threshold: float) -> np.ndarray:
    """Heuristic (6, 6) covariance of one scan-to-scan step (x y z rx ry rz).

    sigma_t = inlier threshold / sqrt(inliers), at least 1 cm; sigma_r = sigma_t / 10 m lever
    arm. A documented stand-in until the core exposes the ICP Hessian.
    """
    sigma_t = max(inlier_threshold / np.sqrt(max(num_inliers, 1)), 0.01)
    return np.diag([sigma_t ** 2] * 3 + [(sigma_t / 10.0) ** 2] * 3)


def fill_twist(odom: Odometry, T_prev_curr: np.ndarray, dt_ns: int) -> None:
    """Twist (child frame) from the last step's motion over ``dt_ns``; untouched if dt <= 0."""
    if dt_ns <= 0:
        return
    dt = dt_ns * 1e-9
    R = T_prev_curr[:3, :3]
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    w = axis / (2 * np.sin(angle)) * angle / dt if angle > 1e-9 else axis / (2 * dt)
    t = odom.twist.twist
    t.linear.x, t.linear.y, t.linear.z = (float(x) for x in T_prev_curr[:3, 3] / dt)
    t.angular.x, t.angular.y, t.angular.z = (float(x) for x in w)


def diagnostics_array(name: str, level: str, message: str, values: Mapping[str, Any],
                      hardware_id: str, stamp: Time) -> DiagnosticArray:
    """One DiagnosticStatus ('ok' | 'warn' | 'error') with every value as a string."""
    status = DiagnosticStatus(level=LEVELS[level], name=name, message=message[:500],
                              hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg
