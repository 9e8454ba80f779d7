"""The trajectory / validation part of report.json."""

from __future__ import annotations

import math
from typing import Any

from paintopt.types import Trajectory, Validation


def _num(x: float, scale: float = 1.0, nd: int = 6) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x) * scale, nd)


def trajectory_report(trajectory: Trajectory, validation: Validation) -> dict[str, Any]:
    """Report keys of the timing stage; lengths in mm, angles in deg, times in s.

    ``collisions`` and ``min_clearance_mm`` are None when no collision world was checked;
    ``tcp_speed_within_tolerance`` is the share of spray-on length within ``limits.speed_tolerance``
    (5 % by default) of the paint speed, None when nothing is sprayed; ``tcp_speed_within_5pct``
    is the same figure under its old name (whatever the tolerance), kept for one release.
    """
    coll = validation.check("collision")
    return {
        "ok": validation.ok,
        "joint_limit_violations": validation.joint_limit_violations,
        "collisions": None if coll.skipped else validation.collisions,
        "min_clearance_mm": None if coll.skipped else _num(validation.min_clearance, 1000.0, 3),
        "duration_s": _num(trajectory.duration, 1.0, 4),
        "samples": int(len(trajectory.t)),
        "dt_s": trajectory.dt,
        "tcp_speed_within_tolerance": _num(validation.speed_share, 1.0, 4),
        "tcp_speed_within_5pct": _num(validation.speed_share, 1.0, 4),  # old name, one release
        "max_position_error_mm": _num(validation.max_position_error, 1000.0, 4),
        "max_axis_error_deg": _num(validation.max_axis_error_deg, 1.0, 4),
        "validation": validation.to_dict(),
    }
