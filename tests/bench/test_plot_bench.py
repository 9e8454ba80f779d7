"""The bench plots and the CLI command on synthetic figures (no pipeline run)."""

from __future__ import annotations

import json

from paintopt.bench.scaling import analyse


def _scaling():
    cloud = [{"status": "ok", "rays": n, "peak_rss_mb": 200 + n / 1e4,
              "times_s": {s: {"median": 1e-6 * n, "min": 0.9e-6 * n, "max": 1.1e-6 * n}
                          for s in ("raycast", "preprocess", "normals", "scan", "path")}} for n in (1e4, 1e5, 1e6)]
    wp = [{"status": "ok", "waypoints": n, "peak_rss_mb": 300.0,
           "times_s": {s: {"median": 1e-4 * n, "min": 1e-4 * n, "max": 1e-4 * n}
                       for s in ("path", "ik", "timing", "validate", "paint", "solve")}} for n in (250, 1000, 4000)]
    sc = {"solver": "casadi", "cloud": {"rows": cloud}, "waypoints": {"rows": wp}}
    sc.update(analyse(sc))
    return sc


def test_plots_write_pngs(tmp_path):
    from paintopt.bench.scaling import CLOUD_STAGES, WAYPOINT_STAGES
    from paintopt.bench.suite import STAGES
    from paintopt.viz.plot_bench import plot_scaling, plot_suite

    p = plot_scaling(_scaling(), tmp_path / "scaling.png", cloud_stages=CLOUD_STAGES,
                     waypoint_stages=(*WAYPOINT_STAGES, "solve"))
    bench = {"cases": [
        {"problem": "a", "solver": "casadi", "status": "ok",
         "timings_s": {"scan": {"median": 0.2}, "ik": {"median": 0.5},
                       "total": {"median": 0.8, "min": 0.7, "max": 0.9}}},
        {"problem": "b", "solver": "pinv", "status": "failed", "error": "x"}]}
    q = plot_suite(bench, tmp_path / "bench.png", stages=STAGES[:-1])
    for f in (p, q):
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_readme_from_existing_json(tmp_path, capsys):
    from paintopt.cli import main

    (tmp_path / "scaling.json").write_text(json.dumps(_scaling()))
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- bench:start -->\n<!-- bench:end -->\n")
    assert main(["bench", "--out", str(tmp_path), "--write-readme", str(readme)]) == 0
    text = readme.read_text()
    assert "### Scaling" in text and "Not run (`paintopt bench`)" in text
    assert main(["bench", "--out", str(tmp_path), "--readme"]) == 0
    assert "## Performance" in capsys.readouterr().out


def test_cli_bad_solver_is_one_line_error(tmp_path, capsys):
    from paintopt.cli import main

    assert main(["bench", "--solvers", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown solver 'nope'" in err and "Traceback" not in err
