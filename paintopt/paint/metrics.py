"""Film-quality metrics of a paint simulation, the :class:`PaintResult` record and its writers.

Definitions (area-weighted by each point's area):

- **faceable**: a point the spray could face: its normal is within ``max_normal_angle_deg`` of the
  reversed mean spray axis, ``n . (-a_mean) > cos(max_normal_angle_deg)``, wherever it is on the
  surface (the face resting on the table is never sampled). This is what a user means by "the
  part": a steep flank the strokes left out, a region the path never reached, a corner in the
  shadow of a flange all count, painted or not.
- **coverage**: share of the faceable area with thickness >= ``coverage_threshold`` x target.
- **paintable** (the planned footprint): a point is paintable when (1) its normal faces the spray side,
  ``n . (-a_mean) > cos(max_normal_angle_deg)`` where ``a_mean`` is the time-weighted mean spray
  axis while spraying, and (2) it lies in the path's footprint: for at least one spraying time
  sample the ray gun->point meets the standoff plane inside the pattern ellipse scaled by
  ``footprint_scale`` across the stroke, meets the point within ``max_normal_angle_deg`` of its
  normal (a wall the spray only grazes, e.g. a panel's side seen at 88 deg, is not in the
  footprint) and the point is not shadowed. Callers
  that know better (e.g. the points the cloud saw) pass their own mask. For a raster from above
  this is the part's upper surface: on a drum lying on the table (problems/drum.yaml, rastered
  down its flanks) the wall within 85 deg of the top, 39 % of its area; its end caps (walls) and
  underside (facing the table) are not paintable from above.
- **footprint coverage**: share of the paintable area at or above the threshold: how well the
  strokes cover what they were laid over.
- **mean / std / cov / min / max** of the thickness over the paintable area; ``cov = std / mean``
  (the film's uniformity where the path meant to paint).
- **f** (``f_rms``): the RMS deviation of the film from the target over the *faceable* area,
  relative to the target, ``sqrt(sum a (t - T)^2 / sum a) / T``: unlike ``cov`` it counts the
  thin edges, the unpainted flanks and a mean off the target.
- **overspray**: ``1 - deposited / emitted`` where ``emitted`` = the model's closed-form total flux
  x spray-on time and ``deposited`` = sum of thickness x area over *all* surface points.
- **uncovered regions**: faceable points below the coverage threshold, clustered by
  connectivity (neighbours closer than ``link_factor`` x the median point spacing).
- deposited paint never exceeds emitted paint (with shadows on; a surface cannot catch paint that
  another surface in front of it caught): ``overspray >= 0``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class UncoveredRegion:
    """One connected patch of paintable surface below the coverage threshold.

    Attributes:
        centroid: (3,) area-weighted centre [m].
        area: [m^2].
        count: number of surface points.
        mean_thickness_um: mean film there [um].
        members: (count,) indices of its points in the simulation's surface points.
    """

    centroid: np.ndarray
    area: float
    count: int
    mean_thickness_um: float
    members: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "centroid": [float(v) for v in self.centroid],
            "area_m2": float(self.area),
            "points": int(self.count),
            "mean_thickness_um": float(self.mean_thickness_um),
        }


@dataclass(frozen=True)
class PaintResult:
    """Film thickness on the part's surface points and its quality figures.

    Attributes:
        points: (N, 3) surface points [m];  normals: (N, 3) unit normals.
        thickness_um: (N,) film thickness [um].
        area: (N,) surface area each point stands for [m^2].
        paintable: (N,) the planned footprint: the film statistics are taken over it.
        faceable: (N,) points the spray could face: ``coverage`` is taken over it.
        target_thickness_um: the film wanted [um].
        coverage_threshold: share of the target that counts as covered.
        coverage: share of the faceable area at or above threshold x target.
        footprint_coverage: share of the paintable area at or above threshold x target.
        mean_thickness_um, std_um, cov, min_um, max_um: film statistics over the paintable area.
        emitted_volume: paint sprayed [um m^2] (1 um m^2 = 1 cm^3 of wet film).
        deposited_volume: paint landed on the surface points [um m^2].
        overspray: share of the sprayed paint that missed the part, ``1 - deposited / emitted``.
        uncovered: uncovered regions, largest first.
        spray_time_s: total spray-on time [s].
        n_samples: time sub-samples integrated.
        model: spray model name.
        extra: anything else worth reporting.
        history: when each point's film built up (:class:`~paintopt.paint.history.FilmHistory`),
            if the simulation recorded it; not part of :meth:`to_dict`.
    """

    points: np.ndarray
    normals: np.ndarray
    thickness_um: np.ndarray
    area: np.ndarray
    paintable: np.ndarray
    target_thickness_um: float
    coverage_threshold: float
    coverage: float
    footprint_coverage: float
    faceable: np.ndarray
    mean_thickness_um: float
    std_um: float
    cov: float
    min_um: float
    max_um: float
    emitted_volume: float
    deposited_volume: float
    overspray: float
    uncovered: tuple[UncoveredRegion, ...]
    spray_time_s: float
    n_samples: int
    model: str
    extra: dict[str, Any] = field(default_factory=dict)
    history: Any = field(default=None, repr=False)

    @property
    def paintable_area(self) -> float:
        return float(self.area[self.paintable].sum())

    @property
    def faceable_area(self) -> float:
        return float(self.area[self.faceable].sum())

    @property
    def unpainted(self) -> np.ndarray:
        """(N,) faceable points below ``coverage_threshold`` x the target: what :attr:`uncovered` clusters."""
        limit = self.coverage_threshold * self.target_thickness_um
        return np.asarray(self.faceable, bool) & (self.thickness_um < limit)

    @property
    def f_rms(self) -> float:
        """RMS deviation from the target over the faceable area, area-weighted, as a share of the target."""
        return film_rms(self.thickness_um, self.area, self.faceable, self.target_thickness_um)

    @property
    def uncovered_area(self) -> float:
        """Faceable area below the coverage threshold [m^2]."""
        return float(sum(r.area for r in self.uncovered))

    def to_report_dict(self, *, max_regions: int = 20) -> dict[str, Any]:
        """The ``paint`` section of report.json."""
        return {
            "model": self.model,
            "target_thickness_um": self.target_thickness_um,
            "coverage_threshold": self.coverage_threshold,
            "coverage": self.coverage,
            "footprint_coverage": self.footprint_coverage,
            "faceable_area_m2": self.faceable_area,
            "uncovered_area_m2": self.uncovered_area,
            "mean_thickness_um": self.mean_thickness_um,
            "std_um": self.std_um,
            "cov": self.cov,
            "f_rms": self.f_rms,
            "min_um": self.min_um,
            "max_um": self.max_um,
            "overspray": self.overspray,
            "emitted_volume_um_m2": self.emitted_volume,
            "deposited_volume_um_m2": self.deposited_volume,
            "paintable_area_m2": self.paintable_area,
            "surface_points": int(len(self.points)),
            "paintable_points": int(self.paintable.sum()),
            "faceable_points": int(self.faceable.sum()),
            "spray_time_s": self.spray_time_s,
            "time_samples": self.n_samples,
            "uncovered_regions": [r.to_dict() for r in self.uncovered[:max_regions]],
            "uncovered_region_count": len(self.uncovered),
            "transfer_efficiency": self.transfer_efficiency,
            **self.extremes(),
            **self.extra,
        }

    @property
    def transfer_efficiency(self) -> float:
        """Share of the sprayed paint that lands on the part, ``deposited / emitted`` (0 if none sprayed)."""
        return float(self.deposited_volume / self.emitted_volume) if self.emitted_volume > 0 else 0.0

    def extremes(self) -> dict[str, Any]:
        """Where the film over the planned footprint is thinnest and thickest: xyz [m] and film [um]."""
        idx = np.flatnonzero(self.paintable)
        if not len(idx):
            return {"thinnest_xyz": None, "thickest_xyz": None}
        lo, hi = idx[np.argmin(self.thickness_um[idx])], idx[np.argmax(self.thickness_um[idx])]
        return {"thinnest_xyz": [round(float(v), 4) for v in self.points[lo]],
                "thinnest_um": float(self.thickness_um[lo]),
                "thickest_xyz": [round(float(v), 4) for v in self.points[hi]],
                "thickest_um": float(self.thickness_um[hi])}


def film_rms(thickness_um: np.ndarray, area: np.ndarray, mask: np.ndarray, target_um: float) -> float:
    """``sqrt(sum a (t - T)^2 / sum a) / T`` over ``mask`` (NaN when it holds no area)."""
    m = np.asarray(mask, dtype=bool)
    a = np.asarray(area, dtype=float)[m]
    if not m.any() or a.sum() <= 0 or target_um <= 0:
        return float("nan")
    dev = np.asarray(thickness_um, dtype=float)[m] - target_um
    return float(np.sqrt(np.sum(a * dev * dev) / a.sum()) / target_um)


def weighted_stats(values: np.ndarray, weights: np.ndarray) -> tuple[float, float, float, float]:
    """``(mean, std, min, max)`` of ``values`` weighted by ``weights`` (NaNs if empty)."""
    if values.size == 0 or weights.sum() <= 0:
        return (float("nan"),) * 4
    mean = float(np.average(values, weights=weights))
    std = float(np.sqrt(np.average((values - mean) ** 2, weights=weights)))
    return mean, std, float(values.min()), float(values.max())


def median_spacing(points: np.ndarray) -> float:
    """Median distance from each point to its nearest neighbour [m]."""
    if len(points) < 2:
        return 0.0
    d, _ = cKDTree(points).query(points, k=2)
    return float(np.median(d[:, 1]))


def uncovered_regions(
    points: np.ndarray,
    area: np.ndarray,
    thickness: np.ndarray,
    mask: np.ndarray,
    *,
    link: float,
) -> tuple[UncoveredRegion, ...]:
    """Cluster the points selected by ``mask`` into connected regions (neighbours closer than ``link`` [m])."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return ()
    pts = points[idx]
    pairs = cKDTree(pts).query_pairs(link, output_type="ndarray")
    n = len(idx)
    graph = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        if len(pairs)
        else coo_matrix((n, n))
    )
    n_comp, labels = connected_components(graph, directed=False)
    a = area[idx]
    out = []
    for c in range(n_comp):
        sel = labels == c
        w = a[sel]
        tot = float(w.sum())
        cen = (pts[sel] * w[:, None]).sum(axis=0) / tot if tot > 0 else pts[sel].mean(axis=0)
        out.append(
            UncoveredRegion(
                centroid=cen, area=tot, count=int(sel.sum()), mean_thickness_um=float(thickness[idx][sel].mean()),
                members=idx[sel],
            )
        )
    out.sort(key=lambda r: (-r.area, -r.count))
    return tuple(out)


def compute_metrics(
    *,
    points: np.ndarray,
    normals: np.ndarray,
    thickness_um: np.ndarray,
    area: np.ndarray,
    paintable: np.ndarray,
    target_thickness_um: float,
    emitted_volume: float,
    spray_time_s: float,
    n_samples: int,
    model: str,
    coverage_threshold: float = 0.5,
    link_factor: float = 2.5,
    extra: dict[str, Any] | None = None,
    faceable: np.ndarray | None = None,
) -> PaintResult:
    """Assemble a :class:`PaintResult` from a thickness field (see the module docstring for
    definitions). ``faceable`` defaults to ``paintable`` (a caller that knows only one set)."""
    paintable = np.asarray(paintable, dtype=bool)
    faceable = paintable | np.asarray(faceable, dtype=bool) if faceable is not None else paintable
    th = thickness_um[paintable]
    w = area[paintable]
    mean, std, tmin, tmax = weighted_stats(th, w)
    limit = coverage_threshold * target_thickness_um

    def covered_share(mask: np.ndarray) -> float:
        wm = area[mask]
        return float(wm[thickness_um[mask] >= limit].sum() / wm.sum()) if wm.sum() > 0 else 0.0

    deposited = float((thickness_um * area).sum())
    overspray = float(1.0 - deposited / emitted_volume) if emitted_volume > 0 else 0.0
    link = link_factor * median_spacing(points[faceable]) if faceable.sum() > 1 else 0.0
    regions = uncovered_regions(points, area, thickness_um, faceable & (thickness_um < limit), link=max(link, 1e-9))
    return PaintResult(
        points=points,
        normals=normals,
        thickness_um=thickness_um,
        area=area,
        paintable=paintable,
        target_thickness_um=float(target_thickness_um),
        coverage_threshold=float(coverage_threshold),
        coverage=covered_share(faceable),
        footprint_coverage=covered_share(paintable),
        faceable=faceable,
        mean_thickness_um=mean,
        std_um=std,
        cov=float(std / mean) if mean and mean > 0 else float("nan"),
        min_um=tmin,
        max_um=tmax,
        emitted_volume=float(emitted_volume),
        deposited_volume=deposited,
        overspray=overspray,
        uncovered=regions,
        spray_time_s=float(spray_time_s),
        n_samples=int(n_samples),
        model=model,
        extra=dict(extra or {}),
    )


def thickness_colors(thickness_um: np.ndarray, *, vmax: float) -> np.ndarray:
    """(N, 3) uint8 viridis colours of the thickness on ``[0, vmax]`` [um]."""
    from paintopt._colormap import colormap_rgb

    x = np.clip(np.asarray(thickness_um) / max(vmax, 1e-12), 0.0, 1.0)
    return (colormap_rgb("viridis", x) * 255.0 + 0.5).astype(np.uint8)


def write_thickness_ply(path: Path | str, result: PaintResult, *, vmax: float | None = None) -> Path:
    """Write ``thickness.ply``: binary little-endian PLY, one vertex per surface point.

    Vertex properties: ``x y z`` [m] (float32), ``nx ny nz``, ``red green blue`` (viridis of the
    thickness on ``[0, vmax]``, default 2 x target), ``thickness_um`` [um] and ``paintable``
    (uchar 0/1). A companion ``<name>.npy`` holds the float64 thickness.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    vmax = 2.0 * result.target_thickness_um if vmax is None else vmax
    n = len(result.points)
    dtype = np.dtype(
        [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
         ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("thickness_um", "<f4"), ("paintable", "u1")]
    )
    rec = np.empty(n, dtype=dtype)
    for i, k in enumerate(("x", "y", "z")):
        rec[k] = result.points[:, i]
        rec["n" + k] = result.normals[:, i]
    rgb = thickness_colors(result.thickness_um, vmax=vmax)
    rec["red"], rec["green"], rec["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    rec["thickness_um"] = result.thickness_um
    rec["paintable"] = result.paintable.astype(np.uint8)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment paintopt film thickness [um]\n"
        f"element vertex {n}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "property float thickness_um\nproperty uchar paintable\nend_header\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(rec.tobytes())
    np.save(path.with_suffix(".npy"), result.thickness_um)
    log.info("wrote %s (%d points)", path, n)
    return path
