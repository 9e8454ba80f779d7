"""The robot: a Pinocchio model of a serial arm with its base pose baked in.

``Robot.from_urdf`` loads any serial-arm URDF (kinematic, collision and visual models) and
multiplies the base pose into the placements hanging off the universe (the first joint, and
frames and geometry objects attached to the universe), so that every frame the model computes is
in the world frame. The model is fixed; a solve mutates a ``pin.Data`` from
:meth:`Robot.create_data` (model/data separation as in Pinocchio). Methods take an optional
``data``; without it they use one private Data of this Robot (not thread-safe).

Units: [m], [rad], [rad/s], [rad/s^2].
"""

from __future__ import annotations

import logging
import math
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
import yaml

from paintopt.exceptions import RobotModelError

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import RobotSpec
    from paintopt.robot.casadi_kinematics import CasadiKinematics

log = logging.getLogger(__name__)

_LIMIT_KEYS = ("velocity", "acceleration", "lower", "upper")


def _load_urdf(urdf: Path) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    if not urdf.is_file():
        raise RobotModelError(f"URDF not found: {urdf}")
    # mesh files may be given relative to the URDF or as package:// URIs
    dirs = [str(urdf.parent), str(urdf.parent.parent), str(urdf.parent.parent.parent)]
    from paintopt._stdio import native_stderr_to_log

    try:
        with native_stderr_to_log("urdfdom"):
            model, collision, visual = pin.buildModelsFromUrdf(str(urdf), dirs)
    except (ValueError, RuntimeError, OSError) as exc:
        raise RobotModelError(f"{urdf}: invalid URDF: {str(exc).strip()}") from None
    return model, collision, visual


def _check_serial(model: pin.Model, urdf: Path) -> None:
    if model.njoints < 2:
        raise RobotModelError(f"{urdf}: the URDF has no movable joint")
    if model.nq != model.nv:
        raise RobotModelError(
            f"{urdf}: only 1-DoF revolute/prismatic joints are supported (nq={model.nq}, nv={model.nv}); "
            "give continuous joints finite limits (type revolute)"
        )
    for j in range(1, model.njoints):
        if model.parents[j] != j - 1:
            raise RobotModelError(
                f"{urdf}: not a serial chain: joint '{model.names[j]}' is not the child of the previous joint"
            )


def _bake_base_pose(model: pin.Model, geoms: tuple[pin.GeometryModel, ...], base: pin.SE3) -> None:
    """Move everything attached to the universe by ``base`` (world <- base), in place."""
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = base * model.jointPlacements[j]
    for f in range(1, model.nframes):  # frame 0 is the universe = world itself
        frame = model.frames[f]
        if frame.parentJoint == 0:
            frame.placement = base * frame.placement
            model.frames[f] = frame
    for gm in geoms:
        for g in gm.geometryObjects:
            if g.parentJoint == 0:
                g.placement = base * g.placement


def _read_limits(path: Path, joint_names: list[str]) -> dict[str, dict[str, float]]:
    """Parse a limits YAML: ``joints: {name: {velocity, acceleration, [lower], [upper]}}``."""
    if not path.is_file():
        raise RobotModelError(f"limits file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise RobotModelError(f"{path}: invalid YAML: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("joints"), dict):
        raise RobotModelError(f"{path}: must hold a mapping 'joints: {{joint_name: {{velocity, acceleration}}}}'")
    joints = data["joints"]
    unknown = sorted(set(joints) - set(joint_names))
    if unknown:
        raise RobotModelError(f"{path}: joints.{unknown[0]}: unknown joint (the URDF has {', '.join(joint_names)})")
    out: dict[str, dict[str, float]] = {}
    for name in joint_names:
        entry = joints.get(name)
        if not isinstance(entry, dict):
            raise RobotModelError(f"{path}: joints.{name}: missing (needs velocity and acceleration)")
        bad = sorted(set(entry) - set(_LIMIT_KEYS))
        if bad:
            raise RobotModelError(f"{path}: joints.{name}.{bad[0]}: unknown key (allowed: {', '.join(_LIMIT_KEYS)})")
        vals: dict[str, float] = {}
        for key in _LIMIT_KEYS:
            if key not in entry:
                if key in ("velocity", "acceleration"):
                    raise RobotModelError(f"{path}: joints.{name}.{key}: required key is missing")
                continue
            v = entry[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise RobotModelError(f"{path}: joints.{name}.{key}: must be a finite number, got {v!r}")
            if key in ("velocity", "acceleration") and v <= 0:
                raise RobotModelError(f"{path}: joints.{name}.{key}: must be > 0, got {v!r}")
            vals[key] = float(v)
        if "lower" in vals and "upper" in vals and vals["lower"] >= vals["upper"]:
            raise RobotModelError(
                f"{path}: joints.{name}: lower must be below upper, got {vals['lower']} >= {vals['upper']}"
            )
        out[name] = vals
    return out


class Robot:
    """A serial arm: fixed Pinocchio models (world frame) and its limits.

    Attributes:
        model: ``pin.Model`` with the base pose baked in (every frame in world).
        collision_model, visual_model: ``pin.GeometryModel`` (world frame likewise).
        nq: number of joints.
        joint_names: the movable joints in chain order.
        lower, upper: position limits (nq,) [rad].
        velocity_limit: (nq,) [rad/s].
        acceleration_limit: (nq,) [rad/s^2]; ``inf`` when no limits YAML gave them.
        q_home: nominal configuration (nq,) [rad].
        base_pose: (4, 4) world <- base.
        base_frame, tcp_frame: frame names; urdf_path, limits_path: the source files.
    """

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel,
        visual_model: pin.GeometryModel,
        *,
        base_pose: np.ndarray,
        base_frame: str,
        tcp_frame: str,
        lower: np.ndarray,
        upper: np.ndarray,
        velocity_limit: np.ndarray,
        acceleration_limit: np.ndarray,
        q_home: np.ndarray,
        urdf_path: Path | None = None,
        limits_path: Path | None = None,
    ) -> None:
        self.model = model
        self.collision_model = collision_model
        self.visual_model = visual_model
        self.nq = int(model.nq)
        self.joint_names = [str(n) for n in list(model.names)[1:]]
        self.base_pose = np.array(base_pose, dtype=float)
        self.base_frame = base_frame
        self.tcp_frame = tcp_frame
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        self.acceleration_limit = np.asarray(acceleration_limit, dtype=float)
        self.q_home = np.asarray(q_home, dtype=float)
        self.urdf_path = urdf_path
        self.limits_path = limits_path
        self._base_id = self.frame_id(base_frame)
        self._tcp_id = self.frame_id(tcp_frame)
        self._data = model.createData()
        for arr in (self.lower, self.upper, self.velocity_limit, self.acceleration_limit, self.q_home, self.base_pose):
            arr.setflags(write=False)

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_urdf(
        cls,
        urdf: Path | str,
        *,
        base_pose: np.ndarray | None = None,
        base_frame: str = "base",
        tcp_frame: str = "tcp",
        limits_yaml: Path | str | None = None,
        q_home: np.ndarray | None = None,
    ) -> "Robot":
        """Load a serial arm.

        Args:
            urdf: the URDF file (its root link is the robot base).
            base_pose: (4, 4) world <- base; default identity.
            base_frame: frame that ``fk_base`` is relative to.
            tcp_frame: default frame of ``fk`` and ``jacobian``.
            limits_yaml: velocity [rad/s] / acceleration [rad/s^2] (and optional lower/upper
                [rad]) per joint; default: URDF velocity limits, infinite acceleration.
            q_home: nominal configuration [rad]; default mid-range clipped zero.
        """
        urdf = Path(urdf)
        model, collision, visual = _load_urdf(urdf)
        _check_serial(model, urdf)
        base = np.eye(4) if base_pose is None else np.asarray(base_pose, dtype=float)
        if base.shape != (4, 4) or not np.allclose(base[:3, :3] @ base[:3, :3].T, np.eye(3), atol=1e-6):
            raise RobotModelError(f"base_pose must be a (4, 4) rigid transform, got {np.array2string(base)}")
        _bake_base_pose(model, (collision, visual), pin.SE3(base))
        names = [str(n) for n in list(model.names)[1:]]
        lower = np.array(model.lowerPositionLimit, dtype=float)
        upper = np.array(model.upperPositionLimit, dtype=float)
        vel = np.array(model.velocityLimit, dtype=float)
        acc = np.full(model.nq, np.inf)
        limits_path = None
        if limits_yaml is not None:
            limits_path = Path(limits_yaml)
            lim = _read_limits(limits_path, names)
            for i, n in enumerate(names):
                vel[i] = lim[n]["velocity"]
                acc[i] = lim[n]["acceleration"]
                lower[i] = max(lower[i], lim[n].get("lower", -np.inf))
                upper[i] = min(upper[i], lim[n].get("upper", np.inf))
                if lower[i] >= upper[i]:
                    raise RobotModelError(
                        f"{limits_path}: joints.{n}: lower/upper leave no range inside the URDF limits"
                    )
        else:
            log.debug("no limits YAML for %s: URDF velocity limits, no acceleration limit", urdf.name)
        if not np.all(np.isfinite(lower) & np.isfinite(upper)):
            raise RobotModelError(f"{urdf}: every joint needs finite position limits")
        if np.any(vel <= 0):
            bad = names[int(np.argmax(vel <= 0))]
            raise RobotModelError(f"{urdf}: joint '{bad}' has no velocity limit (URDF limit velocity or limits YAML)")
        if q_home is None:
            q_home = np.clip(np.zeros(model.nq), lower, upper)
        q_home = np.asarray(q_home, dtype=float)
        if q_home.shape != (model.nq,):
            # any serial arm: one value per joint of the URDF, checked once the model is known
            raise RobotModelError(f"robot.q_home: must have {model.nq} values (one per joint of {urdf}), "
                                  f"got {q_home.size}")
        if np.any(q_home < lower - 1e-9) or np.any(q_home > upper + 1e-9):
            raise RobotModelError(f"q_home {np.round(q_home, 4).tolist()} [rad] lies outside the joint limits")
        return cls(
            model,
            collision,
            visual,
            base_pose=base,
            base_frame=base_frame,
            tcp_frame=tcp_frame,
            lower=lower,
            upper=upper,
            velocity_limit=vel,
            acceleration_limit=acc,
            q_home=q_home,
            urdf_path=urdf,
            limits_path=limits_path,
        )

    # ------------------------------------------------------------------ frames

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``; RobotModelError naming the known frames if absent."""
        if not self.model.existFrame(name):
            known = ", ".join(f.name for f in self.model.frames if f.type in (pin.BODY, pin.OP_FRAME))
            raise RobotModelError(f"unknown frame '{name}' in {self.urdf_path or self.model.name}; frames: {known}")
        return int(self.model.getFrameId(name))

    def create_data(self) -> pin.Data:
        """A fresh ``pin.Data`` for this model (one per solver / thread)."""
        return self.model.createData()

    def _q(self, q: Any) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"q must have shape ({self.nq},), got {q.shape}")
        return q

    def _fid(self, frame: str | int | None) -> int:
        if frame is None:
            return self._tcp_id
        return int(frame) if isinstance(frame, (int, np.integer)) else self.frame_id(frame)

    # ------------------------------------------------------------------ kinematics

    def fk(self, q: Any, frame: str | int | None = None, data: pin.Data | None = None) -> np.ndarray:
        """World pose (4, 4) of ``frame`` (default the tcp) at ``q`` [rad]."""
        data = self._data if data is None else data
        fid = self._fid(frame)
        pin.forwardKinematics(self.model, data, self._q(q))
        return pin.updateFramePlacement(self.model, data, fid).homogeneous.copy()

    def fk_base(self, q: Any, frame: str | int | None = None, data: pin.Data | None = None) -> np.ndarray:
        """Pose (4, 4) of ``frame`` relative to the base frame."""
        data = self._data if data is None else data
        fid = self._fid(frame)
        pin.forwardKinematics(self.model, data, self._q(q))
        base = pin.updateFramePlacement(self.model, data, self._base_id)
        return (base.actInv(pin.updateFramePlacement(self.model, data, fid))).homogeneous.copy()

    def fk_batch(self, qs: Any, frame: str | int | None = None, data: pin.Data | None = None) -> np.ndarray:
        """World poses (N, 4, 4) of ``frame`` for configurations ``qs`` (N, nq) [rad]."""
        qs = np.asarray(qs, dtype=float).reshape(-1, self.nq)
        data = self._data if data is None else data
        fid = self._fid(frame)
        out = np.empty((qs.shape[0], 4, 4))
        for k, q in enumerate(qs):
            pin.forwardKinematics(self.model, data, q)
            out[k] = pin.updateFramePlacement(self.model, data, fid).homogeneous
        return out

    def jacobian(self, q: Any, frame: str | int | None = None, data: pin.Data | None = None) -> np.ndarray:
        """Frame Jacobian (6, nq), rows [linear; angular], LOCAL_WORLD_ALIGNED."""
        data = self._data if data is None else data
        return pin.computeFrameJacobian(
            self.model, data, self._q(q), self._fid(frame), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        ).copy()

    def within_limits(self, q: Any, *, tol: float = 1e-9) -> bool:
        """True if ``lower - tol <= q <= upper + tol`` [rad]."""
        q = self._q(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    @cached_property
    def casadi(self) -> "CasadiKinematics":
        """Symbolic CasADi kinematics of this model (built on first use, then cached)."""
        from paintopt.robot.casadi_kinematics import CasadiKinematics

        return CasadiKinematics(self.model)

    def __repr__(self) -> str:
        name = self.urdf_path.name if self.urdf_path else self.model.name
        return f"Robot({name}, nq={self.nq}, tcp={self.tcp_frame!r})"


def load_robot(spec: "RobotSpec") -> Robot:
    """The Robot of a problem's ``robot`` section (q_home there is in [deg])."""
    from paintopt.problem import PACKAGE_ROOT
    from paintopt.resources import robots_dir

    def resolve(path: Path) -> Path:
        # a relative "robots/..." path names a shipped robot file, else the checkout's
        path = Path(path)
        if path.is_absolute() or path.exists():
            return path
        if path.parts and path.parts[0] == "robots" and (robots_dir().joinpath(*path.parts[1:])).exists():
            return robots_dir().joinpath(*path.parts[1:])
        return PACKAGE_ROOT / path

    return Robot.from_urdf(
        resolve(spec.urdf),
        base_pose=spec.base_pose.matrix(),
        base_frame=spec.base_frame,
        tcp_frame=spec.tcp_frame,
        limits_yaml=resolve(spec.limits),
        q_home=np.radians(np.asarray(spec.q_home, dtype=float)),
    )
