"""Gun trigger lead / lag: the valve opens and closes a fixed delay after its output is switched.

Three states on the trajectory's time base (samples ``t_k = k dt``, each holding on ``[t_k, t_k+1)``):

- the **valve state** wanted, ``Trajectory.spray``: paint on where the planner wants it (the strokes);
  the validator, the report and the paint-use figures count this;
- the **command**, the digital output the controller switches (:func:`spray_command`): every
  switch-on ``spray.trigger_on_s`` and every switch-off ``spray.trigger_off_s`` earlier, rounded to
  the nearest sample (URScript switches an output between two ``servoj`` calls only);
- the **actual valve state** (:func:`valve_intervals`): open from a command switch-on plus
  ``trigger_on_s`` to the command switch-off plus ``trigger_off_s``, in continuous time. It differs
  from the wanted state by the rounding (at most ``dt / 2``), and where the command could not be
  moved: a switch-on earlier than the trajectory's start opens the valve late, an off gap shorter
  than the delays can bridge keeps it open. The paint simulation uses it
  (:func:`valve_flow`), so the film shows what the gun really does.

With both delays 0 the command is the wanted state and the actual valve state is the wanted one.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from paintopt._arrays import true_runs

log = logging.getLogger(__name__)


def delay_samples(delay: float, dt: float) -> int:
    """A delay [s] as whole samples of ``dt`` [s], rounded to the nearest (halves up)."""
    return int(math.floor(delay / dt + 0.5 + 1e-9)) if delay > 0 and dt > 0 else 0


def spray_command(spray: np.ndarray, dt: float, *, trigger_on_s: float, trigger_off_s: float) -> np.ndarray:
    """(K,) the valve output to switch, sample-and-hold, so the valve follows ``spray`` (K,).

    Each run of spray-on samples ``[a, b)`` becomes the command run ``[a - n_on, b - n_off)`` with
    ``n = round(delay / dt)``; the switch-on is clipped to sample 0 (logged: the valve then opens
    late), a run is kept at least one sample long, and runs that come to overlap merge.
    """
    on = np.asarray(spray, dtype=bool)
    n_on, n_off = delay_samples(trigger_on_s, dt), delay_samples(trigger_off_s, dt)
    if n_on == 0 and n_off == 0:
        return on.copy()
    cmd = np.zeros(len(on), dtype=bool)
    for a, b in true_runs(on):
        ca = a - n_on
        if ca < 0:
            log.warning("spray trigger: the spray-on at %.3f s needs the valve output %.3f s before the start; "
                        "it is switched at the start and the valve opens %.3f s late", a * dt, -ca * dt, -ca * dt)
            ca = 0
        # a run the end lag would swallow still gets one sample of command
        cb = max(b - n_off if b < len(on) else len(on), ca + 1)
        cmd[ca:cb] = True
    return cmd


def valve_intervals(
    command: np.ndarray, t: np.ndarray, *, trigger_on_s: float, trigger_off_s: float
) -> list[tuple[float, float]]:
    """Times ``[(open, close), ...]`` [s] the valve is really open, clipped to ``[t_0, t_K-1]``.

    A command run ``[a, b)`` opens the valve at ``t_a + trigger_on_s`` and closes it at
    ``t_b + trigger_off_s`` (``t_b`` = the last sample's time for a run to the end: the program
    switches the output off after the last sample). Overlapping intervals merge.
    """
    t = np.asarray(t, dtype=float)
    out: list[tuple[float, float]] = []
    if len(t) == 0:
        return out
    for a, b in true_runs(np.asarray(command, dtype=bool)):
        t_open = float(t[a]) + trigger_on_s
        t_close = float(t[min(b, len(t) - 1)]) + trigger_off_s
        t_open, t_close = max(t_open, float(t[0])), min(t_close, float(t[-1]))
        if t_close <= t_open:
            continue
        if out and t_open <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], t_close))
        else:
            out.append((t_open, t_close))
    return out


def flow_level(spray: np.ndarray, flow: np.ndarray | None) -> np.ndarray:
    """(K,) the flow the gun is set to at each sample, valve open or not: ``flow`` where the spray
    is on; where it is off the flow of the next spray-on sample (the setting the valve opens to),
    after the last one the last setting; 1 = full flow when ``flow`` is None."""
    on = np.asarray(spray, dtype=bool)
    if flow is None or not on.any():
        return np.ones(len(on))
    f = np.asarray(flow, dtype=float)
    idx = np.flatnonzero(on)
    nxt = np.searchsorted(idx, np.arange(len(on)))  # first spray-on sample at or after k
    return np.where(on, f, f[idx[np.minimum(nxt, len(idx) - 1)]])


def valve_flow(
    t: np.ndarray,
    spray: np.ndarray,
    flow: np.ndarray | None,
    *,
    dt: float,
    trigger_on_s: float,
    trigger_off_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The actual valve state as sample-and-hold flow on a refined time base: ``(t' (K',), flow' (K',))``.

    ``t'`` is ``t`` with the valve's switch times (:func:`valve_intervals` of :func:`spray_command`)
    added; ``flow'`` is the :func:`flow_level` while the valve is open, else 0. With both delays 0
    it is ``(t, flow fraction)`` unchanged.
    """
    t = np.asarray(t, dtype=float)
    on = np.asarray(spray, dtype=bool)
    level = flow_level(on, flow)
    if trigger_on_s == 0 and trigger_off_s == 0:
        return t, np.where(on, level, 0.0)
    cmd = spray_command(on, dt, trigger_on_s=trigger_on_s, trigger_off_s=trigger_off_s)
    iv = valve_intervals(cmd, t, trigger_on_s=trigger_on_s, trigger_off_s=trigger_off_s)
    if not iv:
        return t, np.zeros(len(t))
    edges = np.array([x for pair in iv for x in pair], dtype=float)
    # switch times that fall on a sample (to round-off) are that sample
    j = np.clip(np.searchsorted(t, edges), 1, max(len(t) - 1, 1)) if len(t) > 1 else np.zeros(len(edges), int)
    gap = np.minimum(np.abs(edges - t[j]), np.abs(edges - t[j - 1])) if len(t) > 1 else np.abs(edges - t[0])
    tt = np.union1d(t, edges[gap > 1e-9])
    opens = np.array([a for a, _ in iv])
    closes = np.array([b for _, b in iv])
    i = np.searchsorted(opens - 1e-9, tt, side="right") - 1  # the last interval opened by then
    opened = (i >= 0) & (tt < closes[np.maximum(i, 0)] - 1e-9)
    k = np.clip(np.searchsorted(t, tt + 1e-9, side="right") - 1, 0, len(t) - 1)
    return tt, np.where(opened, level[k], 0.0)
