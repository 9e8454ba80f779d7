"""Tool tilt: the spray axis leans away from the surface normal where the exact axis fails.

A painter tilts the gun where the arm cannot hold it square to the surface (the wrist would hit
the part, the pose is out of reach or beyond a joint limit). After the IK, every stroke waypoint
it could not place is solved again with the spray axis tilted by up to ``ik.max_tilt_deg`` about
the **spray spot** (the point ``standoff`` ahead of the nozzle): the spot on the surface and the
standoff stay, only the direction the gun comes from changes. Tilts are tried smallest first
(:data:`TILT_STEPS_DEG`, each in :data:`AZIMUTHS` directions about the axis); of the candidates
the independent check accepts (reached, within limits, clear), the one nearest the previous
configuration wins. With ``ik.standoff_band`` the gun may also stand up to that much nearer to
or farther from the spot (along its axis): the square pose at the nearer / farther standoff is
tried first, then each tilt at the nominal standoff, then at the nearer / farther one. The
waypoint's target pose becomes the tilted pose, so the validator checks the trajectory against
what was planned, and the paint simulation (which uses the actual gun pose) shows what the tilt
and the standoff change cost in film.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from paintopt.types import STATUS_OK, STATUS_SKIPPED, JointPath, ToolPath

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.ik.base import IKSolver

log = logging.getLogger(__name__)

#: tilt angles tried, smallest first [deg] (those above ``ik.max_tilt_deg`` are dropped)
TILT_STEPS_DEG = (5.0, 10.0, 15.0, 20.0)
#: directions about the spray axis the tilt is tried in
AZIMUTHS = 8
#: a tilted solution farther than this from the previous configuration is a flip, taken only
#: when no nearer one exists [rad]
NEAR_STEP = 0.5


@dataclass(frozen=True)
class TiltReport:
    """``tried`` waypoints, the ``tilted`` ones (index, stroke, tilt [deg], standoff change [m]), and
    per stroke the largest tilt and standoff change."""

    tried: int
    tilted: tuple[dict[str, Any], ...]

    def as_dict(self) -> dict[str, Any]:
        per: dict[int, float] = {}
        moved: dict[int, float] = {}
        for t in self.tilted:
            per[t["stroke"]] = max(per.get(t["stroke"], 0.0), t["tilt_deg"])
            d = t["standoff_change_m"]
            if d:
                moved[t["stroke"]] = max(moved.get(t["stroke"], 0.0), abs(d))
        return {"tried": self.tried, "tilted": len(self.tilted),
                "max_tilt_deg": max((t["tilt_deg"] for t in self.tilted), default=0.0),
                "max_tilt_deg_per_stroke": {str(k): round(v, 3) for k, v in sorted(per.items())},
                "standoff_changed": sum(1 for t in self.tilted if t["standoff_change_m"]),
                "max_standoff_change_m_per_stroke": {str(k): round(v, 4) for k, v in sorted(moved.items())},
                "waypoints": list(self.tilted)}


def tilted_pose(pose: np.ndarray, standoff: float, tilt_deg: float, azimuth: float, *,
                standoff_change: float = 0.0) -> np.ndarray:
    """``pose`` (tcp, +z = spray axis) turned by ``tilt_deg`` about the axis ``cos(azimuth) x +
    sin(azimuth) y`` of its own frame, through the spray spot ``standoff`` [m] ahead on +z; the
    nozzle then stands ``standoff + standoff_change`` [m] from the spot."""
    a = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    t = np.radians(tilt_deg)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    r_local = np.eye(3) + np.sin(t) * k + (1.0 - np.cos(t)) * (k @ k)  # Rodrigues
    out = np.eye(4)
    out[:3, :3] = pose[:3, :3] @ r_local
    spot = pose[:3, 3] + standoff * pose[:3, 2]
    out[:3, 3] = spot - (standoff + standoff_change) * out[:3, 2]
    return out


def tilt_failed_waypoints(
    ik: IKSolver, tool_path: ToolPath, joint_path: JointPath, *, max_tilt_deg: float,
    standoff_band: float = 0.0,
) -> tuple[ToolPath, JointPath, TiltReport]:
    """Re-solve the stroke waypoints the IK left out (status ``skipped``, stroke >= 0) with the
    spray axis tilted (see the module docstring).

    Args:
        ik: the :class:`~paintopt.ik.base.IKSolver` that solved the path (its ``solve_pose``
            and independent ``check``).
        tool_path, joint_path: the IK's input and output.
        max_tilt_deg: largest tilt [deg].
        standoff_band: largest change of the standoff either way [m]; with ``max_tilt_deg`` 0
            as well, everything is left as it is.

    Returns:
        the tool path with the tilted waypoints' target poses, the joint path with their
        configurations (status ``ok``, the tilt in the reason), and the report.
    """
    if not 0.0 <= standoff_band < float(tool_path.standoff):
        raise ValueError(f"standoff_band must be in [0, standoff {tool_path.standoff:g} m), got {standoff_band!r}")
    steps = [s for s in TILT_STEPS_DEG if s <= max_tilt_deg + 1e-9]
    changes = [0.0] + ([-standoff_band, standoff_band] if standoff_band > 0 else [])
    # candidate (tilt, standoff change) levels, least change first; the square pose itself failed
    levels = [(deg, d) for deg in [0.0, *steps] for d in changes if deg or d]
    status = np.asarray(joint_path.status)
    stroke = np.asarray(tool_path.stroke)
    todo = np.flatnonzero((status == STATUS_SKIPPED) & (stroke >= 0))
    if not levels or not len(todo):
        return tool_path, joint_path, TiltReport(0, ())
    q = np.asarray(joint_path.q, dtype=float).copy()
    poses = np.asarray(tool_path.poses, dtype=float).copy()
    new_status = status.astype("U16")
    reasons = list(joint_path.reasons or [""] * len(joint_path))
    pos_err = np.asarray(joint_path.position_error, dtype=float).copy()
    axis_err = np.asarray(joint_path.axis_error_deg, dtype=float).copy()
    clear = np.asarray(joint_path.min_clearance, dtype=float).copy()
    ok = new_status == STATUS_OK
    tilted: list[dict[str, Any]] = []
    azimuths = np.arange(AZIMUTHS) * (2.0 * np.pi / AZIMUTHS)
    cheap = getattr(ik, "cheap", False)
    ik.cheap = True  # fast-path restarts only: a tilt the fast path cannot find is not worth an NLP
    try:
        for w in todo.tolist():
            found = _tilt_one(ik, w, q, poses, ok, stroke, float(tool_path.standoff), levels, azimuths)
            if found is None:
                continue
            qw, target, chk, deg, az, d = found
            q[w], poses[w] = qw, target
            new_status[w], ok[w] = STATUS_OK, True
            how = f"{deg:g} deg, azimuth {np.degrees(az):.0f} deg" if deg else "0 deg"
            if d:
                how += f", standoff {1000 * d:+.0f} mm"
            reasons[w] = f"{TILTED}{how} (the square pose failed: {reasons[w]})"
            pos_err[w], axis_err[w], clear[w] = chk.position_error, chk.axis_error_deg, chk.min_clearance
            tilted.append({"waypoint": int(w), "stroke": int(stroke[w]), "tilt_deg": float(deg),
                           "azimuth_deg": round(float(np.degrees(az)), 1), "standoff_change_m": float(d)})
    finally:
        ik.cheap = cheap
    if tilted:
        log.info("tilt: %d of %d left-out stroke waypoints placed with the gun tilted (up to %g deg) or its "
                 "standoff changed (%d)", len(tilted), len(todo), max(t["tilt_deg"] for t in tilted),
                 sum(1 for t in tilted if t["standoff_change_m"]))
    tp = replace(tool_path, poses=poses, strokes=None)  # the stroke records no longer match the poses
    jp = replace(joint_path, q=q, status=new_status, reasons=tuple(reasons), position_error=pos_err,
                 axis_error_deg=axis_err, min_clearance=clear)
    return tp, jp, TiltReport(len(todo), tuple(tilted))


#: how a tilted waypoint's reason starts (the spray breaks where the tilt changes)
TILTED = "tilted "


def tilt_key(reason: str) -> str:
    """The tilt a waypoint was placed with ("" = square), from its reason."""
    return reason.split(" (", 1)[0] if reason.startswith(TILTED) else ""


def _tilt_one(ik: IKSolver, w: int, q: np.ndarray, poses: np.ndarray, ok: np.ndarray, stroke: np.ndarray,
              standoff: float, levels: list[tuple[float, float]], azimuths: np.ndarray) -> tuple | None:
    """The first (tilt, standoff change) level of ``levels`` that places waypoint ``w`` (nearest the
    seed among the accepted ones; a level whose nearest is a flip only wins when no later one is near)."""
    # seed: the nearest placed waypoint of the same stroke (before it first), else of any
    mine = np.flatnonzero(ok & (stroke == stroke[w]))
    if not len(mine):
        mine = np.flatnonzero(ok)
    if not len(mine):
        return None
    before = mine[mine < w]
    seed = q[before[-1]] if len(before) else q[mine[mine > w][0]]
    best = None
    for deg, d in levels:
        for az in azimuths if deg else azimuths[:1]:
            target = tilted_pose(poses[w], standoff, deg, float(az), standoff_change=d)
            r = ik.solve_pose(target, seed)
            chk = ik.check(r.q, target)
            if chk.status != STATUS_OK:
                continue
            step = float(np.max(np.abs(r.q - seed)))
            if best is None or step < best[0]:
                best = (step, r.q, target, chk, deg, float(az) if deg else 0.0, d)
        if best is not None and best[0] <= NEAR_STEP:
            break  # the least change that keeps to the branch
    return None if best is None else best[1:]
