"""``paintopt bench``: run the suite / scaling / IK comparison, write JSON and plots, render the README.

The CLI passes a rich ``Console`` for the tables and progress lines; nothing here prints on
its own.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from paintopt.app import readme as _readme
from paintopt.bench import scaling as _scaling
from paintopt.bench import suite as _suite

log = logging.getLogger(__name__)

BENCH_JSON, SCALING_JSON, COMPARE_JSON, WALL_JSON = "bench.json", "scaling.json", "compare.json", "wall.json"
BATCH_JSON = "batch.json"
PAINT_JSON = "paint.json"


@dataclass(frozen=True)
class BenchRequest:
    """What ``paintopt bench`` was asked to do (see the CLI's help for each option)."""

    problems: Path
    out: Path
    solvers: tuple[str, ...] = ("casadi", "pinv")
    repeats: int = 3
    warmup: int = 1
    quick: bool = False
    suite: bool = True
    scaling: bool = False
    compare: bool = False
    n_random: int = 10_000
    scaling_problem: Path | None = None
    cloud_sizes: tuple[int, ...] | None = None
    waypoint_sizes: tuple[int, ...] | None = None
    real: Path | None = None
    wall: bool = False
    batch: bool = False
    paint: bool = False
    paint_real: Path | None = None
    readme: bool = False
    write_readme: Path | None = None
    timeout_s: float = 900.0


def run_bench(req: BenchRequest, console: Any) -> int:
    """Run what ``req`` asks; returns the exit code (1 if a case failed, else 0)."""
    from paintopt.exceptions import PaintoptError

    if req.repeats < 1 or req.warmup < 0:
        raise PaintoptError(f"bench: --repeats must be >= 1 and --warmup >= 0, got {req.repeats}, {req.warmup}")
    from paintopt.export.folder import check_output_dir, record_files

    writes = req.suite or req.scaling or req.compare or req.wall or req.batch or req.paint
    out = Path(req.out)
    if writes:  # never into a folder of the user's; --readme alone only reads the JSON files there
        out = check_output_dir(req.out, merge=True)
        out.mkdir(parents=True, exist_ok=True)
        record_files(out, [], command="bench")
    started = time.time()
    failed = 0
    repeats, warmup = (1, 0) if req.quick else (req.repeats, req.warmup)
    say = lambda s: console.print(f"[dim]bench:[/dim] {s}")
    if req.suite:
        files = _suite.problem_files(req.problems)
        settings = _suite.BenchSettings(solvers=req.solvers, repeats=repeats, warmup=warmup,
                                        timeout_s=req.timeout_s)
        bench = _suite.run_suite(files, settings, progress=say)
        if req.real is not None:
            bench["real_cases"], bench["real_notes"] = _real_suite(req, say)
        path = _suite.write_json(out / BENCH_JSON, bench)
        from paintopt.viz.plot_bench import plot_suite

        plot_suite(bench, out / "bench.png", stages=_suite.STAGES[:-1])
        console.print(_suite.suite_table(bench))
        for note in bench.get("real_notes", []):
            console.print(f"[yellow]real parts:[/yellow] {note}")
        for c in bench["cases"] + bench.get("real_cases", []):
            if c["status"] != "ok":
                failed += 1
                console.print(f"[red]failed[/red] {c.get('problem')} / {c['solver']}: {c.get('error')}")
        console.print(f"-> {path}, {out / 'bench.png'}")
    if req.wall:
        from paintopt.bench.wall import command_wall_times

        wall = command_wall_times(_default_problem(req.problems), repeats=1 if req.quick else max(req.repeats, 3),
                                  warmup=1, timeout_s=req.timeout_s, progress=say)
        failed += _write_section(out / WALL_JSON, wall, "wall-time bench", _readme.render_wall, console)
    if req.scaling:
        problem = req.scaling_problem or _default_problem(req.problems)
        sc = _scaling.run_scaling(
            problem,
            cloud_sizes=req.cloud_sizes if req.cloud_sizes is not None
            else (_scaling.CLOUD_SIZES_QUICK if req.quick else _scaling.CLOUD_SIZES),
            waypoint_sizes=req.waypoint_sizes if req.waypoint_sizes is not None
            else (_scaling.WAYPOINT_SIZES_QUICK if req.quick else _scaling.WAYPOINT_SIZES),
            solver=req.solvers[0], repeats=1 if req.quick else max(1, min(req.repeats, 3)),
            timeout_s=max(req.timeout_s, 1800.0), progress=say,
        )
        path = _suite.write_json(out / SCALING_JSON, sc)
        plot = _scaling.write_plot(sc, out)
        for t in _scaling.scaling_tables(sc):
            console.print(t)
        names = [f"{n} ({s})" for s in ("cloud", "waypoints") for n in sc["superlinear"][s]]
        console.print("super-linear stages: " + (", ".join(names) if names else "none"))
        console.print(f"-> {path}, {plot}")
    if req.compare:
        folder = req.problems if Path(req.problems).is_dir() else Path(req.problems).parent
        n_random = min(req.n_random, 1000) if req.quick else req.n_random
        say(f"compare-IK: random set of {n_random} poses and every problem's path")
        cmp = _suite.run_compare(folder, n_random=n_random, out_dir=out / "compare_ik",
                                 timeout_s=max(req.timeout_s, 3600.0))
        path = _suite.write_json(out / COMPARE_JSON, cmp)
        if cmp.get("status") != "ok":
            failed += 1
            console.print(f"[red]compare-IK failed[/red]: {cmp.get('error')}")
        else:
            console.print(_readme.render(None, None, cmp).split("### IK solvers", 1)[-1].strip())
        console.print(f"-> {path}")
    if req.batch:
        from paintopt.bench.batch import batch_throughput

        folder = req.problems if Path(req.problems).is_dir() else Path(req.problems).parent
        bt = batch_throughput(folder, workers=2, timeout_s=max(req.timeout_s, 1800.0), progress=say)
        failed += _write_section(out / BATCH_JSON, bt, "batch throughput", _readme.render_batch, console)
    if req.paint:
        from paintopt.bench.paint import paint_bench

        pb = paint_bench(req.problems, req.paint_real, timeout_s=req.timeout_s, progress=say)
        failed += _write_section(out / PAINT_JSON, pb, "paint bench", _readme.render_paint, console)
    if req.readme or req.write_readme:
        text = render_from(out)
        if req.write_readme:
            _readme.write_section(req.write_readme, text)
            console.print(f"performance section written into {req.write_readme}")
        else:
            console.print(text, markup=False, highlight=False)
    # the manifest lists what this run wrote, so a later run (or solve --out) knows them as paintopt's
    if writes:
        record_files(out, [p for p in out.rglob("*") if p.is_file() and p.stat().st_mtime >= started - 1],
                     command="bench")
    return 1 if failed else 0


def _write_section(path: Path, data: dict[str, Any], what: str, render: Any, console: Any) -> int:
    """Write a section's JSON (with the time and machine) and print its table; 1 if it failed."""
    written = _suite.write_json(path, {"created": _suite.now_iso(), "machine": _suite.machine_info(), **data})
    ok = data.get("status") == "ok"
    if ok:
        console.print(render(data), markup=False, highlight=False)
    else:
        console.print(f"[red]{what} failed[/red]: {data.get('error')}")
    console.print(f"-> {written}")
    return 0 if ok else 1


def _real_suite(req: BenchRequest, say: Any) -> tuple[list[dict[str, Any]], list[str]]:
    """The real-part problems (``req.real``), first solver, one timed run each: a case whose data
    file is absent (a clone without ``../shared``) is listed in the notes, not run."""
    from paintopt.exceptions import PaintoptError
    from paintopt.problem import load_problem

    assert req.real is not None  # only called with a real-part folder
    real = Path(req.real)
    if not real.is_dir():
        return [], [f"{real}: no such folder"]
    runnable, notes = [], []
    for f in _suite.problem_files(real):
        try:
            load_problem(f)
            runnable.append(f)
        except PaintoptError as exc:
            notes.append(f"{f.name} not run: {exc}")
    if not runnable:
        return [], notes
    settings = _suite.BenchSettings(solvers=req.solvers[:1], repeats=1, warmup=0, timeout_s=req.timeout_s)
    return _suite.run_suite(runnable, settings, progress=say)["cases"], notes


def render_from(out: Path | str) -> str:
    """The README section from the JSON files in ``out`` (missing ones count as not measured)."""
    out = Path(out)
    return _readme.render(_suite.read_json(out / BENCH_JSON), _suite.read_json(out / SCALING_JSON),
                          _suite.read_json(out / COMPARE_JSON), wall=_suite.read_json(out / WALL_JSON),
                          batch=_suite.read_json(out / BATCH_JSON), paint=_suite.read_json(out / PAINT_JSON))


def _default_problem(problems: Path) -> Path:
    problems = Path(problems)
    if problems.is_file():
        return problems
    d = problems / "default.yaml"
    return d if d.is_file() else _suite.problem_files(problems)[0]


def parse_solvers(text: str) -> tuple[str, ...]:
    """``"casadi,pinv"`` -> ("casadi", "pinv"), checked against the solver registry (a
    ``module.path:ClassName`` is imported and registered)."""
    from paintopt.exceptions import PaintoptError
    from paintopt.ik.registry import resolve_solver, solver_names

    names = tuple(s.strip() for s in text.split(",") if s.strip())
    if not names:
        raise PaintoptError(f"bench: --solvers: unknown solver {text!r}; known: {', '.join(solver_names())}")
    for s in names:
        try:
            resolve_solver(s)
        except PaintoptError:
            raise PaintoptError(f"bench: --solvers: unknown solver {s!r}; known: {', '.join(solver_names())}") from None
    return names


def sizes_arg(text: str) -> tuple[int, ...]:
    """``"1e4,3e4"`` -> (10000, 30000); an empty string -> () (skip that sweep)."""
    from paintopt.exceptions import PaintoptError

    try:
        sizes = tuple(int(float(x)) for x in text.split(",") if x.strip())
    except ValueError:
        raise PaintoptError(f"bench: sizes must be a comma list of numbers, got {text!r}") from None
    if any(n <= 0 for n in sizes):
        raise PaintoptError(f"bench: sizes must be positive, got {text!r}")
    return sizes
