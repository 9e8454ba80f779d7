"""Fit the spray model to film profiles measured across straight stripes (``paintopt calibrate``).

A stripe is one straight pass of the gun at a known speed ``v`` [m/s] and standoff ``h_s`` [m]
over a flat panel square to the spray axis; its film is measured along a line across it. The
stripe's film is what the planner's own model predicts for that pass: the film rate on the
pattern plane (:class:`~paintopt.paint.models.SprayModel`) integrated along the pass,

- ``direction: across`` (the gun as on a stroke, pattern width across the stripe): the model's
  closed-form :meth:`~paintopt.paint.models.SprayModel.stroke_profile`,
  ``P(u) = (1/v) int T(u, w) dw``;
- ``direction: along`` (the gun turned 90 deg about its axis, pattern length across the stripe):
  ``Q(w) = (1/v) int T(u, w) du`` (:func:`along_profile`, Gauss-Jacobi quadrature of the
  double-beta rate; the Gaussian is round, so ``Q = P``);

and projected to the stripe's standoff: a panel at ``h_s`` gets ``(h / h_s) P(y h / h_s)`` at
``y`` across, with ``h`` the standoff the fitted pattern is defined on (the problem's
``coverage.standoff``). Every stripe has its own centre offset (fitted, reported), since the
measurement's zero is rarely the pass's centre line.

Across stripes alone see the double-beta pattern only through ``Tmax * length * B(1/2, beta2)``,
``width`` and ``beta1``: ``length`` and ``beta2`` are then held at given values and the fit says
so. An ``along`` stripe makes all five identifiable.

The fit is :func:`scipy.optimize.least_squares` on the film residuals [um]; one-sigma parameter
uncertainties come from its Jacobian at the optimum, ``s^2 (J^T J)^-1`` with
``s^2 = RSS / (N - p)``. The measurement noise is estimated from each profile's point-to-point
scatter (the residual of every point from the line through its two neighbours), or given; a fit
whose RMS residual is well above it is reported as a misfit: the model family does not describe
the gun.

Stripe files (CSV, documented in docs/calibration.md): ``#`` comment lines, ``# speed_m_s: V``,
``# standoff_m: H``, ``# direction: across|along`` header keys; a header row with a position
column ``position_mm`` or ``position_m`` and ``film_um``; one row per measured point.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.special import beta as beta_fn
from scipy.special import roots_jacobi

from paintopt.exceptions import PaintoptError
from paintopt.paint.models import DoubleBetaModel, GaussianModel, SprayModel

log = logging.getLogger(__name__)

#: largest stripe file read [bytes]: a profile is a few hundred points
MAX_FILE_BYTES = 50_000_000
#: fewest points a stripe profile may have
MIN_POINTS = 3
#: a fit is a misfit when its RMS residual exceeds this many times the measurement noise
MISFIT_RATIO = 2.0
#: a fitted parameter whose one-sigma uncertainty exceeds this share of its value is flagged
POORLY_DETERMINED = 0.2
#: a profile whose first or last point has more than this share of its peak film is cut short
EDGE_SHARE = 0.1
_HEADER_KEYS = ("speed_m_s", "standoff_m", "direction")
_KEY_LINE = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*?)\s*$")
_BETA_BOUNDS = (1.0, 100.0)  # as spray.beta1 / beta2 accept
_GL_NODES = 96


class CalibrationError(PaintoptError):
    """A stripe file cannot be read or the fit cannot be made.

    Attributes:
        path: the file at fault (None for a fit-level error).
        where: line / column within it ("" if the whole file).
        reason: what is wrong.
    """

    def __init__(self, path: Path | str | None, reason: str, *, where: str = "") -> None:
        self.path = Path(path) if path is not None else None
        self.where = where
        self.reason = reason
        head = f"{self.path}: " if self.path is not None else ""
        super().__init__(head + (f"{where}: " if where else "") + reason)


@dataclass(frozen=True)
class Stripe:
    """One measured stripe.

    Attributes:
        path: the file it came from.
        position: (N,) across the stripe [m], sorted.
        film: (N,) film thickness [um].
        speed: gun speed along the pass [m/s].
        standoff: gun to panel [m].
        direction: ``across`` (pattern width across the stripe) or ``along`` (gun turned 90 deg).
    """

    path: Path
    position: np.ndarray
    film: np.ndarray
    speed: float
    standoff: float
    direction: str = "across"


@dataclass(frozen=True)
class Calibration:
    """A fitted spray model.

    Attributes:
        model: ``beta`` or ``gaussian``.
        params: the ``spray:`` settings found, e.g. ``{"film_rate": .., "beta1": .., ...}``.
        sigma: one-sigma uncertainty of each fitted parameter (same keys and units).
        held: parameters held at a given value (not identifiable from the stripes given).
        offsets: (stripes,) fitted centre of each stripe in its file's coordinates [m].
        offset_sigma: their one-sigma uncertainties [m].
        rms_um: RMS film residual over all points [um].
        rms_per_stripe: RMS residual of each stripe [um].
        noise_um: the measurement noise compared against [um].
        noise_source: ``"estimated"`` (point-to-point scatter) or ``"given"``.
        reference_standoff: the standoff the pattern is defined on [m].
        n_points: points fitted.
        warnings: what the user must know (misfit, a parameter at its bound, ...).
        stripes: the stripes fitted.
        residuals: per stripe, (N,) measured - model [um].
    """

    model: str
    params: dict[str, float]
    sigma: dict[str, float]
    held: dict[str, float]
    offsets: np.ndarray
    offset_sigma: np.ndarray
    rms_um: float
    rms_per_stripe: tuple[float, ...]
    noise_um: float
    noise_source: str
    reference_standoff: float
    n_points: int
    warnings: tuple[str, ...] = ()
    stripes: tuple[Stripe, ...] = field(default=(), repr=False)
    residuals: tuple[np.ndarray, ...] = field(default=(), repr=False)

    @property
    def misfit(self) -> bool:
        """The RMS residual is well above the measurement noise."""
        return any(w.startswith("misfit") for w in self.warnings)



# ----------------------------------------------------------------------------- reading


def _finite(text: str, path: Path, where: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise CalibrationError(path, f"{what} {text!r} is not a number", where=where) from None
    if not math.isfinite(x):
        raise CalibrationError(path, f"{what} {text!r} is not a finite number", where=where)
    return x


def read_stripe(
    path: Path | str, *, speed: float | None = None, standoff: float | None = None, direction: str | None = None
) -> Stripe:
    """Read one stripe CSV (format in the module docstring and docs/calibration.md).

    ``speed`` [m/s], ``standoff`` [m] and ``direction`` fill in what the file's header does not
    give; a file that gives another value than the one passed is an error (which one is right?).

    Raises:
        CalibrationError: naming the file, the line and the column at fault.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise CalibrationError(path, f"{size} bytes; a stripe file may have at most {MAX_FILE_BYTES}")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(path, f"cannot read: {exc}") from None
    header_vals: dict[str, str] = {}
    rows: list[tuple[int, list[str]]] = []
    columns: list[str] | None = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = _KEY_LINE.match(s)
            if m and m.group(1) in _HEADER_KEYS:
                header_vals[m.group(1)] = m.group(2)
            continue
        fields = next(csv.reader(io.StringIO(s)))
        if columns is None:
            columns = [c.strip() for c in fields]
            header_line = lineno
            continue
        rows.append((lineno, [f.strip() for f in fields]))
    if columns is None:
        raise CalibrationError(path, "empty: no header row (position_mm or position_m, film_um) and no data")
    pos_cols = [c for c in ("position_mm", "position_m") if c in columns]
    if len(pos_cols) != 1 or "film_um" not in columns:
        if len(pos_cols) == 2:
            what = "two position columns: give one, position_mm or position_m"
        elif not pos_cols:
            what = "no position column (position_mm or position_m)"
        else:
            what = "no column film_um"
        raise CalibrationError(path, f"{what} (header: {', '.join(columns)})", where=f"line {header_line}")
    ip, jf = columns.index(pos_cols[0]), columns.index("film_um")
    scale = 1e-3 if pos_cols[0] == "position_mm" else 1.0
    pos, film = [], []
    for lineno, f in rows:
        if len(f) != len(columns):
            raise CalibrationError(path, f"{len(f)} fields, the header has {len(columns)}", where=f"line {lineno}")
        pos.append(_finite(f[ip], path, f"line {lineno}, column {pos_cols[0]}", "position"))
        film.append(_finite(f[jf], path, f"line {lineno}, column film_um", "film"))
    if len(pos) < MIN_POINTS:
        raise CalibrationError(path, f"{len(pos)} data row{'s' if len(pos) != 1 else ''}; a stripe profile needs "
                               f"at least {MIN_POINTS}")
    p = np.asarray(pos) * scale
    order = np.argsort(p, kind="stable")
    p, fl = p[order], np.asarray(film)[order]
    if np.ptp(p) <= 0:
        raise CalibrationError(path, "every point is at the same position")
    if not np.max(fl) > 0:
        raise CalibrationError(path, "no film: film_um is never above 0")

    def setting(key: str, given: float | None, unit: str) -> float:
        if key in header_vals:
            v = _finite(header_vals[key], path, f"header {key}", key)
            if given is not None and not math.isclose(v, given, rel_tol=1e-9):
                raise CalibrationError(path, f"the file says {v:g} {unit}, the command line {given:g} {unit}",
                                       where=f"header {key}")
        elif given is None:
            flag = "--speed" if key == "speed_m_s" else "--standoff"
            raise CalibrationError(path, f"{key} unknown: give '# {key}: VALUE' in the file or {flag}")
        else:
            v = given
        if not 0 < v <= 10:
            raise CalibrationError(path, f"must be in (0, 10] {unit}, got {v:g}", where=f"header {key}")
        return v

    v = setting("speed_m_s", speed, "m/s")
    h = setting("standoff_m", standoff, "m")
    d = header_vals.get("direction", direction or "across").strip().lower()
    if d not in ("across", "along"):
        raise CalibrationError(path, f"must be across or along, got {d!r}", where="header direction")
    return Stripe(path=path, position=p, film=fl, speed=v, standoff=h, direction=d)


# ----------------------------------------------------------------------------- forward model


def along_profile(model: SprayModel, w: np.ndarray | float, speed: float) -> np.ndarray:
    """Film [um] at offset ``w`` [m] along the pattern's length axis from a pass with the pattern
    turned 90 deg: ``(1 / speed) int T(u, w) du``.

    Double beta: with ``s = u / a = c x``, ``c = sqrt(1 - w^2 / b^2)``, the rate on the chord is
    ``Tmax c^(2 (beta2 - 1)) (1 - x^2)^(beta2 - 1) (1 - c^2 x^2)^(beta1 - beta2)``; Gauss-Jacobi
    quadrature takes the ``(1 - x^2)^(beta2 - 1)`` weight exactly. Gaussian: round, the stroke profile.
    """
    w = np.asarray(w, dtype=float)
    if isinstance(model, GaussianModel):
        return model.stroke_profile(w, speed)
    if not isinstance(model, DoubleBetaModel):
        raise CalibrationError(None, f"along profile: no quadrature for {type(model).__name__}")
    x, wt = roots_jacobi(_GL_NODES, model.beta2 - 1.0, model.beta2 - 1.0)
    c2 = np.clip(1.0 - (w / model.b) ** 2, 0.0, None)
    c = np.sqrt(c2)
    inner = ((1.0 - c2[..., None] * x**2) ** (model.beta1 - model.beta2)) @ wt
    return model.tmax * model.a * c ** (2.0 * model.beta2 - 1.0) * inner / speed


def stripe_film(model: SprayModel, stripe: Stripe, offset: float, reference_standoff: float) -> np.ndarray:
    """(N,) the film [um] the model predicts at the stripe's measured positions (module docstring)."""
    k = reference_standoff / stripe.standoff
    y = (stripe.position - offset) * k
    prof = model.stroke_profile(y, stripe.speed) if stripe.direction == "across" else along_profile(
        model, y, stripe.speed)
    return k * np.asarray(prof, dtype=float)


# ----------------------------------------------------------------------------- noise


def scatter_noise(position: np.ndarray, film: np.ndarray) -> float:
    """Measurement noise [um] from the point-to-point scatter: every inner point's residual from the
    line through its two neighbours, divided by that residual's noise gain, robust scale (MAD)."""
    x, f = np.asarray(position, dtype=float), np.asarray(film, dtype=float)
    if len(x) < 3:
        return float("nan")
    h1, h2 = x[1:-1] - x[:-2], x[2:] - x[1:-1]
    ok = (h1 > 0) & (h2 > 0)
    if not ok.any():
        return float("nan")
    al = h2[ok] / (h1[ok] + h2[ok])  # weight of the left neighbour
    e = f[1:-1][ok] - (al * f[:-2][ok] + (1.0 - al) * f[2:][ok])
    gain = np.sqrt(1.0 + al**2 + (1.0 - al) ** 2)
    z = e / gain
    return float(1.4826 * np.median(np.abs(z - np.median(z))))


# ----------------------------------------------------------------------------- fit


@dataclass(frozen=True)
class _Family:
    names: tuple[str, ...]
    units: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]


def _families(held: dict[str, float]) -> dict[str, _Family]:
    beta_names = ("film_rate", "beta1", "beta2", "width", "length")
    beta_units = ("um/s", "", "", "m", "m")
    lo = (1e-6, _BETA_BOUNDS[0], _BETA_BOUNDS[0], 1e-4, 1e-4)
    hi = (1e6, _BETA_BOUNDS[1], _BETA_BOUNDS[1], 10.0, 10.0)
    keep = [i for i, n in enumerate(beta_names) if n not in held]
    return {
        "beta": _Family(tuple(beta_names[i] for i in keep), tuple(beta_units[i] for i in keep),
                        tuple(lo[i] for i in keep), tuple(hi[i] for i in keep)),
        "gaussian": _Family(("film_rate", "gaussian_sigma"), ("um/s", "m"), (1e-6, 1e-4), (1e6, 2.5)),
    }


def _make(model: str, p: dict[str, float]) -> SprayModel:
    if model == "beta":
        return DoubleBetaModel(a=p["width"] / 2, b=p["length"] / 2, beta1=p["beta1"], beta2=p["beta2"],
                               tmax=p["film_rate"])
    return GaussianModel(sigma=p["gaussian_sigma"], tmax=p["film_rate"])


def _start(model: str, stripes: Sequence[Stripe], h_ref: float, held: dict[str, float],
           beta1: float) -> dict[str, float]:
    """A first guess from the profiles: extent where the film exceeds 2 % of its peak, the peak."""
    def extent(direction: str) -> float | None:
        ext = []
        for s in stripes:
            if s.direction != direction:
                continue
            on = s.position[s.film > 0.02 * s.film.max()]
            ext.append(0.5 * float(np.ptp(on)) * h_ref / s.standoff if len(on) > 1 else 0.5 * float(np.ptp(s.position)))
        return float(np.median(ext)) if ext else None

    half_w = extent("across") or extent("along") or 0.04
    s0 = max(stripes, key=lambda s: s.film.max())
    peak = float(s0.film.max()) * s0.standoff / h_ref  # on the reference plane
    if model == "gaussian":
        sigma = max(half_w / 2.5, 1e-3)
        return {"film_rate": peak * s0.speed / (math.sqrt(2 * math.pi) * sigma), "gaussian_sigma": sigma}
    half_l = extent("along") or held.get("length", half_w) / 2
    b2 = held.get("beta2", 1.5)
    g = {"beta1": beta1, "beta2": b2, "width": 2.0 * max(half_w, 1e-3), "length": 2.0 * max(half_l, 1e-3)}
    # the peaks of the closed-form profiles: P(0) = Tmax b B(1/2, beta2) / v, Q(0) = Tmax a B(1/2, beta1) / v
    if s0.direction == "across":
        tmax = peak * s0.speed / (half_l * float(beta_fn(0.5, b2)))
    else:
        tmax = peak * s0.speed / (half_w * float(beta_fn(0.5, beta1)))
    g["film_rate"] = tmax
    return {k: v for k, v in g.items() if k not in held}


def calibrate(
    stripes: Sequence[Stripe],
    *,
    model: str = "beta",
    reference_standoff: float | None = None,
    noise_um: float | None = None,
    length: float = 0.04,
    beta2: float = 1.5,
) -> Calibration:
    """Fit ``model`` (``beta`` / ``gaussian``) to the stripes (module docstring).

    Args:
        stripes: the measured stripes (:func:`read_stripe`).
        model: the spray model family to fit.
        reference_standoff: the standoff the fitted pattern is defined on [m] (the problem's
            ``coverage.standoff``); default the stripes' standoff when they share one.
        noise_um: the measurement noise [um] (one sigma); default estimated from the profiles.
        length, beta2: held values [m], [-] of the double beta when no stripe is ``along``.
    """
    from scipy.optimize import least_squares

    if model not in ("beta", "gaussian"):
        raise CalibrationError(None, f"--model: must be beta or gaussian, got {model!r}")
    if not stripes:
        raise CalibrationError(None, "no stripe files")
    standoffs = sorted({s.standoff for s in stripes})
    if reference_standoff is None:
        if len(standoffs) > 1:
            listed = ", ".join(f"{h:g}" for h in standoffs)
            raise CalibrationError(None, f"the stripes were painted at standoffs {listed} m: give the standoff the "
                                   "pattern is defined on (--reference-standoff)")
        reference_standoff = standoffs[0]
    if not 0 < reference_standoff <= 10:
        raise CalibrationError(None, f"--reference-standoff: must be in (0, 10] m, got {reference_standoff:g}")
    if noise_um is not None and not (math.isfinite(noise_um) and noise_um > 0):
        raise CalibrationError(None, f"--noise-um: must be a finite number > 0, got {noise_um:g}")
    if model == "beta" and not any(s.direction == "across" for s in stripes):
        raise CalibrationError(None, "the beta model needs at least one across stripe (the pattern's width lies "
                               "across it); along stripes alone see width only through film_rate x width")
    held: dict[str, float] = {}
    notes: list[str] = []
    if model == "beta" and not any(s.direction == "along" for s in stripes):
        held = {"length": float(length), "beta2": float(beta2)}
        notes.append(f"length and beta2 held at {length:g} m and {beta2:g}: across stripes see them only through "
                     "film_rate x length x B(1/2, beta2); add a stripe painted with the gun turned 90 deg "
                     "(direction: along) to fit them")
    fam = _families(held)[model]
    n_s = len(stripes)
    pos_all = np.concatenate([s.position for s in stripes])
    span = float(np.ptp(pos_all)) + 1.0

    def unpack(x: np.ndarray) -> tuple[dict[str, float], np.ndarray]:
        p = dict(zip(fam.names, (float(v) for v in x[: len(fam.names)]), strict=True))
        p.update(held)
        return p, x[len(fam.names):]

    def residuals(x: np.ndarray) -> np.ndarray:
        p, off = unpack(x)
        m = _make(model, p)
        return np.concatenate([stripe_film(m, s, float(o), reference_standoff) - s.film
                               for s, o in zip(stripes, off, strict=True)])

    lo = np.array([*fam.lower, *([-span] * n_s)])
    hi = np.array([*fam.upper, *([span] * n_s)])
    centres = [float(np.sum(s.position * np.clip(s.film, 0, None)) / np.sum(np.clip(s.film, 0, None)))
               for s in stripes]
    best = None
    # a few starting exponents: the across exponent trades against the width
    for b1 in ((1.3, 2.0, 4.0) if model == "beta" else (2.0,)):
        g = _start(model, stripes, reference_standoff, held, b1)
        x0 = np.clip(np.array([*(g[n] for n in fam.names), *centres]), lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
        try:
            r = least_squares(residuals, x0, bounds=(lo, hi), x_scale="jac", method="trf", max_nfev=2000)
        except ValueError as exc:
            raise CalibrationError(None, f"the fit failed: {exc}") from None
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None
    x = best.x
    n_pts, n_par = len(pos_all), len(x)
    if n_pts <= n_par:
        raise CalibrationError(None, f"{n_pts} points for {n_par} parameters ({', '.join(fam.names)} and one centre "
                               "per stripe): measure more points")
    res = best.fun
    s2 = float(res @ res) / (n_pts - n_par)
    jtj = best.jac.T @ best.jac
    cov = np.linalg.pinv(jtj) * s2
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    params, off = unpack(x)
    params = {n: params[n] for n in fam.names}
    sigma = {n: float(sd[i]) for i, n in enumerate(fam.names)}

    per, resid = [], []
    i0 = 0
    for s in stripes:
        r_s = -res[i0 : i0 + len(s.film)]  # measured - model
        resid.append(r_s)
        per.append(float(np.sqrt(np.mean(r_s**2))))
        i0 += len(s.film)
    rms = float(np.sqrt(np.mean(res**2)))
    if noise_um is None:
        est = [scatter_noise(s.position, s.film) for s in stripes]
        w = np.array([len(s.film) for s in stripes], dtype=float)
        good = np.isfinite(est)
        noise = float(np.sqrt(np.sum(w[good] * np.square(np.asarray(est)[good])) / w[good].sum())) if good.any() \
            else float("nan")
        source = "estimated"
    else:
        noise, source = float(noise_um), "given"
    warnings = list(notes)
    peak = max(float(s.film.max()) for s in stripes)
    # a floor of 0.1 % of the peak: noise-free synthetic profiles are not misfits at round-off
    if math.isfinite(noise) and rms > MISFIT_RATIO * noise + 1e-3 * peak:
        other = "gaussian" if model == "beta" else "beta"
        warnings.append(f"misfit: RMS residual {rms:.3g} um is {rms / max(noise, 1e-12):.1f} x the measurement noise "
                        f"{noise:.3g} um ({source}): the {model} model does not describe these stripes "
                        f"(try --model {other}; check speed, standoff and direction)")
    for i, n in enumerate(fam.names):
        if np.isclose(x[i], fam.lower[i], rtol=1e-6) or np.isclose(x[i], fam.upper[i], rtol=1e-6):
            warnings.append(f"{n} ended at its bound {x[i]:.6g}: the fit wants it beyond, its uncertainty is not "
                            "meaningful")
    for st in stripes:
        edge = max(float(st.film[0]), float(st.film[-1]))
        if edge > EDGE_SHARE * float(st.film.max()):
            warnings.append(f"{st.path.name}: the profile ends at {edge:.3g} um ({100 * edge / st.film.max():.0f} % "
                            "of its peak): measure out to bare panel on both sides, the fit needs the pattern's edges")
    for i, n in enumerate(fam.names):
        if sd[i] > POORLY_DETERMINED * abs(x[i]):
            warnings.append(f"{n} is poorly determined ({_num(x[i])} +- {sd[i]:.2g}, {100 * sd[i] / abs(x[i]):.0f} %)"
                            + (": a beta pattern with large exponents and width is nearly Gaussian; try --model "
                               "gaussian" if model == "beta" and n in ("beta1", "beta2") else ""))
    for w_ in warnings:
        log.debug("calibrate: %s", w_)
    return Calibration(
        model=model, params=params, sigma=sigma, held=held, offsets=np.asarray(off, dtype=float),
        offset_sigma=sd[len(fam.names):], rms_um=rms, rms_per_stripe=tuple(per), noise_um=noise,
        noise_source=source, reference_standoff=float(reference_standoff), n_points=n_pts,
        warnings=tuple(warnings), stripes=tuple(stripes), residuals=tuple(resid),
    )


# ----------------------------------------------------------------------------- output

_UNITS = {"film_rate": "um/s", "width": "m", "length": "m", "gaussian_sigma": "m", "beta1": "", "beta2": ""}


def _num(x: float) -> str:
    return f"{x:.6g}"


def to_yaml(cal: Calibration) -> str:
    """The ``spray:`` section as YAML, the fit's figures as comments (paste it into a problem file)."""
    names = ", ".join(f"{s.path.name} ({s.direction}, {s.speed:g} m/s, {s.standoff:g} m)" for s in cal.stripes)
    lines = [
        f"# paintopt calibrate: {cal.model} model fitted to {len(cal.stripes)} stripes, {cal.n_points} points:",
        f"#   {names}",
        f"# RMS film residual {cal.rms_um:.3g} um; measurement noise {cal.noise_um:.3g} um ({cal.noise_source})",
        f"# the pattern is defined at standoff {cal.reference_standoff:g} m: use with coverage.standoff: "
        f"{cal.reference_standoff:g}",
        "# +- one standard deviation, from the fit's Jacobian at the optimum",
    ]
    lines += [f"# WARNING: {w}" for w in cal.warnings]
    lines.append("spray:")
    lines.append(f"  model: {cal.model}")
    for n, v in cal.params.items():
        unit = f" {_UNITS[n]}" if _UNITS[n] else ""
        lines.append(f"  {n}: {_num(v)}  # +- {cal.sigma[n]:.2g}{unit}")
    for n, v in cal.held.items():
        lines.append(f"  {n}: {_num(v)}  # held, not fitted")
    if cal.model == "gaussian":
        # stroke spacing uses width: the model's nominal 4 sigma
        lines.append(f"  width: {_num(4.0 * cal.params['gaussian_sigma'])}  # 4 sigma (stroke spacing)")
    return "\n".join(lines) + "\n"


def summary(cal: Calibration) -> str:
    """A few lines for the terminal: the fit, per-stripe residuals and centres, the warnings."""
    out = [f"{cal.model} model, {len(cal.stripes)} stripes, {cal.n_points} points: RMS residual {cal.rms_um:.3g} um "
           f"(noise {cal.noise_um:.3g} um, {cal.noise_source})"]
    for n, v in cal.params.items():
        unit = f" {_UNITS[n]}" if _UNITS[n] else ""
        out.append(f"  {n:15s} {_num(v):>10s} +- {cal.sigma[n]:.2g}{unit}")
    for n, v in cal.held.items():
        out.append(f"  {n:15s} {_num(v):>10s} (held)")
    for s, r, o, so in zip(cal.stripes, cal.rms_per_stripe, cal.offsets, cal.offset_sigma, strict=True):
        out.append(f"  {s.path.name}: RMS {r:.3g} um, centre {o * 1e3:.2f} +- {so * 1e3:.2g} mm")
    out += [f"warning: {w}" for w in cal.warnings]
    return "\n".join(out)


def _cli_value(name: str, v: float | None, hi: float = 10.0) -> float | None:
    if v is not None and not (math.isfinite(v) and 0 < v <= hi):
        raise CalibrationError(None, f"{name}: must be a finite number in (0, {hi:g}], got {v:g}")
    return v


def run_calibrate(
    paths: Sequence[Path | str],
    *,
    model: str = "beta",
    out: Path | str | None = None,
    speed: float | None = None,
    standoff: float | None = None,
    reference_standoff: float | None = None,
    noise_um: float | None = None,
    length: float = 0.04,
    beta2: float = 1.5,
) -> tuple[Calibration, str]:
    """``paintopt calibrate``: read the stripes, fit, write the YAML to ``out`` (atomically: a
    temporary file beside it, renamed) when given. Returns the calibration and the YAML text."""
    _cli_value("--speed", speed)
    _cli_value("--standoff", standoff)
    _cli_value("--reference-standoff", reference_standoff)
    _cli_value("--noise-um", noise_um, 1e5)
    _cli_value("--length", length)
    if not (math.isfinite(beta2) and _BETA_BOUNDS[0] <= beta2 <= _BETA_BOUNDS[1]):
        raise CalibrationError(None, f"--beta2: must be in [1, 100], got {beta2:g}")
    if out is not None:
        out = Path(out)
        if out.is_dir():
            raise CalibrationError(out, "is a folder; --out names the YAML file to write")
        if not out.parent.is_dir():
            raise CalibrationError(out, f"its folder {out.parent} does not exist")
    stripes = [read_stripe(p, speed=speed, standoff=standoff) for p in paths]
    cal = calibrate(stripes, model=model, reference_standoff=reference_standoff, noise_um=noise_um,
                    length=length, beta2=beta2)
    text = to_yaml(cal)
    if out is not None:
        from paintopt.export.folder import write_text_atomic

        write_text_atomic(out, text)
    return cal, text
