"""Spray-gun deposition models: film rate on the plane at the standoff, projected onto a surface.

Every model is a :class:`SprayModel`: a film-rate distribution ``T(u, w)`` [um/s] on the plane
perpendicular to the spray axis at the standoff distance ``h`` (the plane the pattern is measured
on), plus the geometric projection of that rate onto any surface point, which the base class does.

Pattern coordinates, in the ``tcp`` frame (x = travel direction, y = across the stroke,
z = spray axis pointing at the surface):

- ``u``: along tcp y, across the stroke; the pattern's long semi-axis ``a = width / 2``;
- ``w``: along tcp x, along the stroke; the short semi-axis ``b = length / 2``.

Elliptical double-beta model (Balkan & Arikan, "Modeling of paint flow rate flux for elliptical
paint sprays by using experimental paint thickness distributions", 1999): inside the ellipse
``u^2/a^2 + w^2/b^2 <= 1``::

    T(u, w) = Tmax (1 - u^2/a^2)^(beta1 - 1) (1 - w^2 / (b^2 (1 - u^2/a^2)))^(beta2 - 1)

i.e. a beta profile of exponent ``beta1 - 1`` along the long axis and, on every chord parallel
to the short axis, a beta profile of exponent ``beta2 - 1`` scaled to that chord's half-length.

Projection onto a surface (the flux-per-solid-angle construction of Conner et al., "Paint
deposition modeling for trajectory planning on automotive surfaces", IEEE T-ASE 2(4), 2005):
a ray from the gun through the surface point ``p`` meets the standoff plane at ``(u, w)``; with
``gp = p - gun``, ``theta`` the angle between ``gp`` and the spray axis and ``alpha`` the angle
between ``-gp`` and the surface normal, the film rate on the surface is::

    T_s(p) = T(u, w) * h^2 cos(alpha) / (|gp|^2 cos^3(theta))

(the plane's area element seen under a solid angle ``dOmega`` is ``h^2 dOmega / cos^3 theta``,
the surface's is ``|gp|^2 dOmega / cos alpha``; the paint volume through ``dOmega`` is the same).
It is zero where the surface faces away from the gun (``cos alpha <= 0``) or lies behind it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.special import beta as beta_fn

from paintopt.problem import SpraySettings


class SprayModel(ABC):
    """Film-rate model of one spray gun at a fixed standoff ``h`` [m].

    Subclasses give the rate on the standoff plane; the base class projects it onto surfaces.
    """

    #: peak film rate on the standoff plane [um/s]
    tmax: float
    #: nominal pattern width across the stroke [m]: stroke spacing = width (1 - overlap)
    width: float

    @abstractmethod
    def plane_rate(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Film rate [um/s] on the standoff plane at ``u`` (across, tcp y) and ``w`` (along, tcp x) [m]."""

    @property
    @abstractmethod
    def extent(self) -> tuple[float, float]:
        """``(half-extent across, half-extent along)`` [m] of the pattern on the plane, outside which the rate is 0."""

    @abstractmethod
    def total_flux(self) -> float:
        """Integral of the plane rate over the plane [um m^2/s] (closed form): paint volume per second."""

    @abstractmethod
    def stroke_profile(self, u: np.ndarray | float, speed: float) -> np.ndarray:
        """Film [um] left on the standoff plane by one straight stroke at ``speed`` [m/s], at offset ``u`` [m].

        ``(1 / speed) * integral of T(u, w) dw`` over the whole pattern (closed form).
        """

    def surface_rate(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        gun: np.ndarray,
        rotation: np.ndarray,
        *,
        standoff: float,
    ) -> np.ndarray:
        """Film rate [um/s] on surface points for gun poses, one pose per point (broadcasting).

        Args:
            points: (..., 3) surface points [m].
            normals: (..., 3) unit outward normals.
            gun: (..., 3) gun (tcp origin) positions [m].
            rotation: (..., 3, 3) tcp orientations (columns: travel x, across y, spray axis z).
            standoff: ``h``, distance of the plane the pattern is defined on [m].
        """
        return self.project(points, normals, gun, rotation, standoff=standoff).rate

    def project(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        gun: np.ndarray,
        rotation: np.ndarray,
        *,
        standoff: float,
    ) -> "Projection":
        """Pattern coordinates, facing test and film rate of surface points (see :meth:`surface_rate`)."""
        gp = points - gun
        # gun-to-point vector in the tcp frame: R^T gp
        lx = np.einsum("...i,...i->...", gp, rotation[..., :, 0])
        ly = np.einsum("...i,...i->...", gp, rotation[..., :, 1])
        lz = np.einsum("...i,...i->...", gp, rotation[..., :, 2])
        dist2 = lx * lx + ly * ly + lz * lz
        dist = np.sqrt(dist2)
        facing = np.einsum("...i,...i->...", gp, normals) < 0.0
        ahead = lz > 1e-9
        inv_lz = standoff / np.where(ahead, lz, 1.0)
        u, w = ly * inv_lz, lx * inv_lz
        cos_alpha = -np.einsum("...i,...i->...", gp, normals) / np.maximum(dist, 1e-12)
        cos_theta = np.where(ahead, lz, 1.0) / np.maximum(dist, 1e-12)
        rate = self.plane_rate(u, w) * (standoff**2 * cos_alpha / (np.maximum(dist2, 1e-24) * cos_theta**3))
        rate = np.where(ahead & facing, rate, 0.0)
        return Projection(u=u, w=w, ahead=ahead, facing=facing, rate=rate)


@dataclass(frozen=True)
class Projection:
    """Surface points seen from gun poses: pattern-plane coordinates ``u`` (across), ``w`` (along) [m],
    ``ahead`` (in front of the gun), ``facing`` (normal towards the gun), film ``rate`` [um/s]."""

    u: np.ndarray
    w: np.ndarray
    ahead: np.ndarray
    facing: np.ndarray
    rate: np.ndarray


class DoubleBetaModel(SprayModel):
    """Elliptical double-beta film-rate model (Balkan & Arikan 1999), see the module docstring.

    Args:
        a: semi-axis across the stroke (tcp y) [m] (``width / 2``).
        b: semi-axis along the stroke (tcp x) [m] (``length / 2``).
        beta1: exponent parameter across (>= 1).
        beta2: exponent parameter along (>= 1).
        tmax: peak film rate [um/s] at the pattern centre.
    """

    def __init__(self, *, a: float, b: float, beta1: float, beta2: float, tmax: float) -> None:
        if a <= 0 or b <= 0 or tmax <= 0 or beta1 < 1 or beta2 < 1:
            raise ValueError(
                f"DoubleBetaModel: need a, b, tmax > 0 and beta1, beta2 >= 1, "
                f"got {a=}, {b=}, {tmax=}, {beta1=}, {beta2=}"
            )
        self.a, self.b, self.beta1, self.beta2, self.tmax = float(a), float(b), float(beta1), float(beta2), float(tmax)
        self.width = 2.0 * self.a

    @property
    def extent(self) -> tuple[float, float]:
        return self.a, self.b

    def plane_rate(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        su = 1.0 - (np.asarray(u) / self.a) ** 2
        inside_u = su > 0.0
        su_safe = np.where(inside_u, su, 1.0)
        sw = 1.0 - (np.asarray(w) / self.b) ** 2 / su_safe
        inside = inside_u & (sw > 0.0)
        val = self.tmax * su_safe ** (self.beta1 - 1.0) * np.where(inside, sw, 1.0) ** (self.beta2 - 1.0)
        return np.where(inside, val, 0.0)

    def total_flux(self) -> float:
        # chord at u: int (1 - w^2/c^2)^(b2-1) dw = c B(1/2, b2), c = b sqrt(1 - u^2/a^2);
        # then int (1 - s^2)^(b1 - 1/2) a ds = a B(1/2, b1 + 1/2)
        return self.tmax * self.a * self.b * float(beta_fn(0.5, self.beta2) * beta_fn(0.5, self.beta1 + 0.5))

    def stroke_profile(self, u: np.ndarray | float, speed: float) -> np.ndarray:
        su = np.clip(1.0 - (np.asarray(u, dtype=float) / self.a) ** 2, 0.0, None)
        return self.tmax * self.b * float(beta_fn(0.5, self.beta2)) * su ** (self.beta1 - 0.5) / speed


class GaussianModel(SprayModel):
    """Circular Gaussian film rate ``Tmax exp(-(u^2 + w^2) / (2 sigma^2))``, cut at ``cutoff`` sigmas.

    The classic simple model (e.g. the Gaussian deposition models surveyed by Conner et al. 2005).
    The truncation removes < 1.2 % of the flux at 3 sigma; totals below use the untruncated form
    corrected by the exact truncated-disc factor ``1 - exp(-cutoff^2 / 2)``.

    Args:
        sigma: standard deviation [m].
        tmax: peak film rate [um/s].
        cutoff: radius of the pattern in sigmas.
        width: nominal width for stroke spacing [m]; default 4 sigma.
    """

    def __init__(self, *, sigma: float, tmax: float, cutoff: float = 3.0, width: float | None = None) -> None:
        if sigma <= 0 or tmax <= 0 or cutoff <= 0:
            raise ValueError(f"GaussianModel: need sigma, tmax, cutoff > 0, got {sigma=}, {tmax=}, {cutoff=}")
        self.sigma, self.tmax, self.cutoff = float(sigma), float(tmax), float(cutoff)
        self.width = 4.0 * self.sigma if width is None else float(width)

    @property
    def extent(self) -> tuple[float, float]:
        r = self.cutoff * self.sigma
        return r, r

    def plane_rate(self, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        r2 = (np.asarray(u) ** 2 + np.asarray(w) ** 2) / self.sigma**2
        return np.where(r2 <= self.cutoff**2, self.tmax * np.exp(-0.5 * r2), 0.0)

    def total_flux(self) -> float:
        return 2.0 * math.pi * self.sigma**2 * self.tmax * (1.0 - math.exp(-0.5 * self.cutoff**2))

    def stroke_profile(self, u: np.ndarray | float, speed: float) -> np.ndarray:
        # chord of the truncated disc at offset u: |w| <= sqrt(R^2 - u^2)
        from scipy.special import erf

        u = np.asarray(u, dtype=float)
        half = np.sqrt(np.clip((self.cutoff * self.sigma) ** 2 - u**2, 0.0, None))
        chord = math.sqrt(2.0 * math.pi) * self.sigma * erf(half / (math.sqrt(2.0) * self.sigma))
        return self.tmax * np.exp(-0.5 * (u / self.sigma) ** 2) * chord / speed


def make_model(settings: SpraySettings) -> SprayModel:
    """The spray model named by ``settings.model`` with the settings' parameters."""
    if settings.model == "beta":
        return DoubleBetaModel(
            a=settings.width / 2.0,
            b=settings.length / 2.0,
            beta1=settings.beta1,
            beta2=settings.beta2,
            tmax=settings.film_rate,
        )
    sigma = settings.gaussian_sigma if settings.gaussian_sigma is not None else settings.width / 4.0
    return GaussianModel(sigma=sigma, tmax=settings.film_rate, width=settings.width)


def film_cov(model: SprayModel, overlap: float) -> float:
    """Coefficient of variation of the film left by infinitely many parallel straight strokes.

    Strokes spaced ``width (1 - overlap)`` apart on the standoff plane; the film is the sum of
    shifted :meth:`SprayModel.stroke_profile`.
    """
    ea = model.extent[0]
    d = model.width * (1.0 - overlap)
    u = np.linspace(0.0, d, 801)[:-1]
    reach = int(math.ceil(ea / d)) + 1
    k = np.arange(-reach, reach + 1)
    film = model.stroke_profile(u[:, None] - k[None, :] * d, 1.0).sum(axis=1)
    return float(film.std() / film.mean())


def uniform_overlap(model: SprayModel | float, *, lo: float = 0.2, hi: float = 0.5) -> tuple[float, float]:
    """Overlap (share of the width) in ``[lo, hi]`` at which parallel strokes make the flattest film.

    ``model`` is a spray model or, as a shorthand, the double-beta ``beta1`` (the across profile
    ``(1 - s^2)^(beta1 - 1/2)`` does not depend on the other parameters). Returns ``(overlap, cov)``
    with the film cov of :func:`film_cov` there.
    """
    from scipy.optimize import minimize_scalar

    if not isinstance(model, SprayModel):
        model = DoubleBetaModel(a=1.0, b=1.0, beta1=float(model), beta2=1.0, tmax=1.0)
    if hi <= lo:
        return float(lo), film_cov(model, lo)
    # scan then polish: the cov has several local minima in overlap
    grid = np.linspace(lo, hi, 61)
    vals = np.array([film_cov(model, o) for o in grid])
    i = int(np.argmin(vals))
    res = minimize_scalar(
        lambda o: film_cov(model, o), bounds=(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]), method="bounded"
    )
    return (float(res.x), float(res.fun)) if res.fun < vals[i] else (float(grid[i]), float(vals[i]))
