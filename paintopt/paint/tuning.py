"""Choose the paint speed (and optionally the stroke overlap) that hits the target film.

For a fixed path driven at constant speed the film scales as ``1 / speed``; the tuner uses that
for its step, then re-simulates to verify (accelerations, turnarounds and the paintable mask
make it only nearly exact) and repeats until the mean is within ``tolerance``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from paintopt.exceptions import PaintError
from paintopt.paint.metrics import PaintResult
from paintopt.paint.models import film_cov, make_model, uniform_overlap
from paintopt.problem import Problem, SpraySettings

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SpeedTuning:
    """What :func:`tune_speed` changed.

    Attributes:
        old_speed, new_speed: paint speed before / after [m/s].
        old_mean_um, new_mean_um: mean film before / after [um].
        target_um: film wanted [um].
        iterations: re-simulations done.
        settings: the spray settings with the new speed.
        result: the verifying simulation at the new speed.
    """

    old_speed: float
    new_speed: float
    old_mean_um: float
    new_mean_um: float
    target_um: float
    iterations: int
    settings: SpraySettings
    result: PaintResult

    @property
    def error(self) -> float:
        """Relative miss of the target, ``new_mean / target - 1``."""
        return self.new_mean_um / self.target_um - 1.0

    def to_dict(self) -> dict[str, float | int]:
        return {
            "old_speed": self.old_speed,
            "new_speed": self.new_speed,
            "old_mean_thickness_um": self.old_mean_um,
            "new_mean_thickness_um": self.new_mean_um,
            "target_thickness_um": self.target_um,
            "iterations": self.iterations,
        }


def tune_speed(
    settings: SpraySettings,
    simulate_at: Callable[[SpraySettings], PaintResult],
    *,
    result: PaintResult | None = None,
    target_um: float | None = None,
    tolerance: float = 0.01,
    max_iterations: int = 4,
    speed_bounds: tuple[float, float] = (1e-3, 5.0),
) -> SpeedTuning:
    """Scale ``settings.paint_speed`` so the mean film meets the target.

    Args:
        settings: current spray settings.
        simulate_at: re-simulates the same path with the given settings (e.g. re-times the path at
            ``settings.paint_speed`` and calls :func:`paintopt.paint.simulate`).
        result: the simulation at ``settings`` if already done.
        target_um: film wanted [um]; default ``settings.target_thickness_um``.
        tolerance: stop when ``|mean / target - 1|`` is below this.
        max_iterations: most re-simulations.
        speed_bounds: allowed speed range [m/s].
    """
    target = float(target_um if target_um is not None else settings.target_thickness_um)
    current = result if result is not None else simulate_at(settings)
    old_speed, old_mean = settings.paint_speed, current.mean_thickness_um
    if not (old_mean > 0):
        raise PaintError(f"tune_speed: the path leaves no film (mean {old_mean}); nothing to scale")
    s, it = settings, 0
    while it < max_iterations and abs(current.mean_thickness_um / target - 1.0) > tolerance:
        # film ~ 1 / speed
        speed = s.paint_speed * current.mean_thickness_um / target
        speed = min(max(speed, speed_bounds[0]), speed_bounds[1])
        s = s.model_copy(update={"paint_speed": speed})
        current = simulate_at(s)
        it += 1
        log.debug("tune_speed: %.4f m/s -> mean %.2f um", speed, current.mean_thickness_um)
    if abs(current.mean_thickness_um / target - 1.0) > tolerance:
        log.warning(
            "tune_speed: mean %.2f um still misses %.2f um after %d runs", current.mean_thickness_um, target, it
        )
    return SpeedTuning(
        old_speed=old_speed,
        new_speed=s.paint_speed,
        old_mean_um=old_mean,
        new_mean_um=current.mean_thickness_um,
        target_um=target,
        iterations=it,
        settings=s,
        result=current,
    )


@dataclass(frozen=True)
class OverlapTrial:
    """One overlap tried by :func:`tune_overlap` and its film."""

    overlap: float
    coverage: float
    cov: float
    mean_um: float


@dataclass(frozen=True)
class OverlapTuning:
    """The overlap chosen by :func:`tune_overlap`, every trial, and the speed tuning at the best."""

    best_overlap: float
    trials: tuple[OverlapTrial, ...]
    speed: SpeedTuning

    def to_dict(self) -> dict:
        return {
            "best_overlap": self.best_overlap,
            "trials": [t.__dict__ for t in self.trials],
            "speed": self.speed.to_dict(),
        }


def tune_overlap(
    settings: SpraySettings,
    replan: Callable[[float, SpraySettings], PaintResult],
    overlaps: Sequence[float],
    *,
    min_coverage: float = 0.99,
    tolerance: float = 0.01,
) -> OverlapTuning:
    """Grid search over stroke overlaps, then :func:`tune_speed` at the best one.

    The best overlap has the lowest film cov among those reaching ``min_coverage`` (if none do,
    the highest coverage). ``replan(overlap, settings)`` must re-plan the path with that overlap and
    simulate it.
    """
    if not overlaps:
        raise PaintError("tune_overlap: no overlaps to try")
    trials, results = [], {}
    for ov in overlaps:
        r = replan(float(ov), settings)
        results[float(ov)] = r
        trials.append(OverlapTrial(overlap=float(ov), coverage=r.coverage, cov=r.cov, mean_um=r.mean_thickness_um))
    ok = [t for t in trials if t.coverage >= min_coverage]
    best = min(ok, key=lambda t: t.cov) if ok else max(trials, key=lambda t: t.coverage)
    speed = tune_speed(
        settings,
        lambda s: replan(best.overlap, s),
        result=results[best.overlap],
        tolerance=tolerance,
    )
    return OverlapTuning(best_overlap=best.overlap, trials=tuple(trials), speed=speed)


@dataclass(frozen=True)
class FilmEstimate:
    """Closed-form film of parallel straight strokes on a flat surface at the standoff.

    Attributes:
        overlap: stroke overlap used (share of the width).
        spacing: stroke spacing ``width (1 - overlap)`` [m].
        stroke_peak_um: film under the centre of a single stroke [um].
        mean_um: mean film of many strokes, ``flux / (speed spacing)`` [um].
        cov: film coefficient of variation across the strokes.
        speed_for_target: paint speed giving ``mean = target`` at this overlap [m/s].
        uniform_overlap: overlap in [0.2, 0.5] with the flattest film, and its cov.
    """

    overlap: float
    spacing: float
    stroke_peak_um: float
    mean_um: float
    cov: float
    speed_for_target: float
    uniform_overlap: tuple[float, float]

    def to_dict(self) -> dict:
        return {**self.__dict__, "uniform_overlap": list(self.uniform_overlap)}


def analytic_film(settings: SpraySettings, *, overlap: float) -> FilmEstimate:
    """What the spray settings give on a flat panel at ``overlap`` (no simulation; see :class:`FilmEstimate`)."""
    if not 0.0 <= overlap < 1.0:
        raise PaintError(f"overlap: must be in [0, 1), got {overlap}")
    model = make_model(settings)
    d = model.width * (1.0 - overlap)
    flux = model.total_flux()
    return FilmEstimate(
        overlap=float(overlap),
        spacing=d,
        stroke_peak_um=float(model.stroke_profile(0.0, settings.paint_speed)),
        mean_um=flux / (settings.paint_speed * d),
        cov=film_cov(model, overlap),
        speed_for_target=flux / (settings.target_thickness_um * d),
        uniform_overlap=uniform_overlap(model),
    )


def spray_report(problem: Problem) -> str:
    """:func:`analytic_film` for a problem's spray settings and coverage overlap, as text (CLI ``paintopt spray``)."""
    est = analytic_film(problem.spray, overlap=problem.coverage.overlap)
    sp = problem.spray
    ov, cov = est.uniform_overlap
    lines = [
        f"spray model {sp.model}: width {sp.width:g} m, length {sp.length:g} m, film rate {sp.film_rate:g} um/s"
        + (f", beta1 {sp.beta1:g}, beta2 {sp.beta2:g}" if sp.model == "beta" else ""),
        f"overlap {est.overlap:g} -> stroke spacing {est.spacing * 1e3:.1f} mm",
        f"single stroke at {sp.paint_speed:g} m/s: {est.stroke_peak_um:.1f} um peak",
        f"flat-panel film: mean {est.mean_um:.1f} um, cov {est.cov * 100:.1f} % (target {sp.target_thickness_um:g} um)",
        f"speed for the target at this overlap: {est.speed_for_target:.3f} m/s",
        f"flattest film: overlap {ov:.3f} (cov {cov * 100:.1f} %)",
    ]
    return "\n".join(lines)
