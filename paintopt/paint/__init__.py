"""Paint deposition: spray models, film accumulation along a trajectory, quality metrics, tuning."""

from paintopt.paint.deposit import (
    estimate_point_area,
    simulate,
    simulate_toolpath,
    simulate_trajectory,
    toolpath_timing,
    trajectory_tcp_poses,
)
from paintopt.paint.metrics import PaintResult, UncoveredRegion, compute_metrics, write_thickness_ply
from paintopt.paint.models import DoubleBetaModel, GaussianModel, SprayModel, make_model, uniform_overlap
from paintopt.paint.stage import PaintSurface, paint_problem, paint_surface, write_paint_outputs

__all__ = [
    "DoubleBetaModel",
    "GaussianModel",
    "PaintResult",
    "PaintSurface",
    "SprayModel",
    "UncoveredRegion",
    "compute_metrics",
    "estimate_point_area",
    "make_model",
    "paint_problem",
    "paint_surface",
    "simulate",
    "simulate_toolpath",
    "simulate_trajectory",
    "toolpath_timing",
    "trajectory_tcp_poses",
    "uniform_overlap",
    "write_paint_outputs",
    "write_thickness_ply",
]
