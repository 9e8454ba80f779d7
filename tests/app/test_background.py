"""Plots and the playback page drawn by a worker process: the same files as drawn in-process,
and drawn in-process when the worker is gone."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import msgpack
import pytest

from paintopt import pipeline
from paintopt.app.background import BackgroundJob, start_jobs
from paintopt.app.solve import write_playback, write_plots
from paintopt.problem import load_problem

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow  # a whole solve, and worker processes
_UUID = re.compile(rb"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


_PLANS: list[pipeline.TimedPlan] = []


@pytest.fixture(scope="module")
def result():
    return pipeline.run(load_problem(ROOT / "problems" / "default.yaml"), on_timed=_PLANS.append)


def test_on_timed_gets_the_results_own_plan(result):
    assert len(_PLANS) == 1
    plan = _PLANS[0]
    assert plan.trajectory is result.trajectory and plan.tool_path is result.tool_path
    assert plan.robot is result.robot and plan.problem is result.problem
    assert plan.cloud.points is result.cloud.points


def test_worker_draws_the_early_plots_then_the_rest(result, tmp_path):
    """The tool-path and trajectory plots from the timed plan, the film plot from the result: the
    same files as drawn here in one go."""
    with BackgroundJob("plots") as job:
        job.early(_PLANS[0])
        job.submit(result, tmp_path / "bg" / "plots")
        payloads = list(job._payloads)
        assert len(payloads) == 2
        job.wait()
    assert job.drawn_by_worker and not any(p.exists() for p in payloads)
    write_plots(result, tmp_path / "here")
    assert _files(tmp_path / "bg" / "plots") == _files(tmp_path / "here")


def test_early_plots_of_a_plan_the_result_did_not_keep_are_drawn_again(result, tmp_path):
    from dataclasses import replace

    stale = replace(_PLANS[0], trajectory=replace(result.trajectory, q=result.trajectory.q[::-1].copy()))
    with BackgroundJob("plots") as job:
        job.early(stale)
        job.submit(result, tmp_path / "bg" / "plots")
        job.wait()
    assert job.drawn_by_worker
    write_plots(result, tmp_path / "here")
    assert _files(tmp_path / "bg" / "plots") == _files(tmp_path / "here")


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _page_without_uuids(path: Path) -> list[bytes]:
    """The page's commands with meshcat's per-run geometry uuids numbered in order of appearance."""
    page = path.read_text(encoding="utf-8")
    block = page.split("var cmds = [", 1)[1].split("];", 1)[0]
    seen: dict[bytes, bytes] = {}
    out = [page.replace(block, "")]  # type: ignore[list-item]
    for s in re.findall(r'"([A-Za-z0-9+/=]+)"', block):
        raw = base64.b64decode(s)
        msgpack.unpackb(raw)  # a whole msgpack message
        out.append(_UUID.sub(lambda m: seen.setdefault(m.group(0), b"%036d" % len(seen)), raw))
    return out


def test_worker_draws_the_same_plots(result, tmp_path):
    with BackgroundJob("plots") as job:
        job.submit(result, tmp_path / "bg" / "plots")
        (payload,) = job._payloads
        assert payload.is_file()
        job.wait()
    assert job.drawn_by_worker and not payload.exists()
    write_plots(result, tmp_path / "here")
    drawn, expected = _files(tmp_path / "bg" / "plots"), _files(tmp_path / "here")
    assert set(drawn) == {"thickness.png", "toolpath.png", "trajectory_joints.png", "trajectory_tcp_path.png",
                          "trajectory_tcp_speed.png"}
    assert drawn == expected


def test_worker_writes_the_same_playback_page(result, tmp_path):
    with start_jobs(["playback"]) as jobs:
        jobs["playback"].submit(result, tmp_path / "bg.html")
        jobs["playback"].wait()
        assert jobs["playback"].drawn_by_worker
    write_playback(result, tmp_path / "here.html")
    assert _page_without_uuids(tmp_path / "bg.html") == _page_without_uuids(tmp_path / "here.html")


def test_a_dead_worker_leaves_the_job_to_this_process(result, tmp_path):
    job = BackgroundJob("plots")
    assert job._proc is not None
    job._proc.kill()
    job._proc.wait()
    job.submit(result, tmp_path / "plots")
    job.wait()
    assert not job.drawn_by_worker
    assert len(list((tmp_path / "plots").glob("*.png"))) == 5


def test_leaving_before_submit_stops_the_worker():
    with start_jobs(["plots"]) as jobs:
        proc = jobs["plots"]._proc
        assert proc is not None and proc.poll() is None
    assert proc.poll() is not None


def test_unknown_job_is_refused():
    with pytest.raises(ValueError, match="unknown background job"):
        BackgroundJob("video")


def test_a_worker_that_overruns_is_stopped_and_the_job_drawn_here(result, tmp_path, monkeypatch):
    import paintopt.app.background as background

    monkeypatch.setattr(background, "WAIT_S", 0.01)  # the worker is still importing matplotlib
    with BackgroundJob("plots") as job:
        job.submit(result, tmp_path / "plots")
        proc = job._proc
        job.wait()
    assert proc is not None and proc.returncode is not None and not job.drawn_by_worker
    assert len(list((tmp_path / "plots").glob("*.png"))) == 5
