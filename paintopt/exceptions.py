"""Exception tree. Every exception carries what is needed to debug it."""

from __future__ import annotations

from pathlib import Path
from typing import Any


class PaintoptError(Exception):
    """Base class of every error paintopt raises on purpose."""


class ProblemError(PaintoptError):
    """A problem file is wrong: unreadable, a wrong key, type or value.

    Attributes:
        path: the problem file.
        key: dotted key path of the offending field (``""`` for the whole file).
        reason: what is wrong, including the offending value.
    """

    def __init__(self, path: Path | str, key: str, reason: str) -> None:
        self.path = Path(path)
        self.key = key
        self.reason = reason
        where = f"{self.path}: {key}: " if key else f"{self.path}: "
        super().__init__(where + reason)


class RobotModelError(PaintoptError):
    """A robot description cannot be loaded or lacks a frame or joint we need."""


class ScanError(PaintoptError):
    """Perception failed: no points, unreadable cloud, part not visible.

    Attributes:
        stage: the pipeline step where it failed (``"load"``, ``"crop"``, ...).
        n_points: points left when it failed, if known.
    """

    def __init__(self, message: str, *, stage: str = "", n_points: int | None = None) -> None:
        self.stage = stage
        self.n_points = n_points
        super().__init__(message)


class CoverageError(PaintoptError):
    """No tool path can be laid on the given cloud with the given settings."""


class IKError(PaintoptError):
    """Inverse kinematics failed for the path."""


class NoSolutionFound(IKError):
    """A waypoint (or a set of them) could not be reached.

    Attributes:
        waypoints: indices of the unreached waypoints.
        reasons: one reason per unreached waypoint.
        result: the partial result (e.g. a ``JointPath``) for inspection.
    """

    def __init__(
        self,
        message: str,
        *,
        waypoints: list[int] | None = None,
        reasons: list[str] | None = None,
        result: Any = None,
    ) -> None:
        self.waypoints = list(waypoints or [])
        self.reasons = list(reasons or [])
        self.result = result
        super().__init__(message)


class TimingError(PaintoptError):
    """Time parameterization failed, e.g. the paint speed is impossible under the limits.

    Attributes:
        result: diagnostic data (e.g. the speed that can be reached).
        slow_waypoints: tool-path waypoints near which the strokes cannot hold the paint speed
            (empty when the limit is not on the strokes themselves).
    """

    def __init__(self, message: str, *, result: Any = None, slow_waypoints: list[int] | None = None) -> None:
        self.result = result
        self.slow_waypoints = list(slow_waypoints or [])
        super().__init__(message)


class ValidationFailed(PaintoptError):
    """The independent validator rejected a trajectory.

    Attributes:
        validation: the ``Validation`` record with every failed check.
    """

    def __init__(self, message: str, *, validation: Any = None) -> None:
        self.validation = validation
        super().__init__(message)


class PaintError(PaintoptError):
    """The paint simulation got inconsistent input (array shapes, empty surface, bad settings)."""


class OutputDirError(PaintoptError):
    """An output folder may not be written: it holds files paintopt did not write, is a protected
    folder (the working folder, the problem's folder, a parent of either, ``/``, ``$HOME``), is
    being written by another process, or cannot be created.

    Attributes:
        path: the folder.
        reason: why it may not be written.
        key: where the folder came from (``--out``, ``outputs.dir``), set by the caller; "" if unknown.
    """

    def __init__(self, path: Path | str, reason: str, *, key: str = "") -> None:
        self.path = Path(path) if str(path) else path
        self.reason = reason
        self.key = key
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.key} {self.path}" if self.key else f"{self.path}"
        return f"{where}: {self.reason}"

    def with_key(self, key: str) -> "OutputDirError":
        """The same error, saying which option or problem key named the folder."""
        return OutputDirError(self.path, self.reason, key=key)
