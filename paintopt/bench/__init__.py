"""Benchmarks: the problem suite, scaling sweeps, the IK comparison, and the README section.

    bench = run_suite(problem_files("problems"), BenchSettings(repeats=3))   # bench.json
    scaling = run_scaling("problems/default.yaml")                          # scaling.json
    compare = run_compare("problems", n_random=10_000)                      # compare.json
    text = render(bench, scaling, compare)                                  # README section

Every measurement runs in a fresh worker process (:mod:`paintopt.bench.worker`) so its peak
memory is measured on its own.
"""

from paintopt.app.readme import render, verdicts, write_section
from paintopt.bench.scaling import fit_loglog, run_scaling, stage_fits, superlinear_stages
from paintopt.bench.suite import BenchSettings, problem_files, run_compare, run_suite

__all__ = [
    "BenchSettings",
    "fit_loglog",
    "problem_files",
    "render",
    "run_compare",
    "run_scaling",
    "run_suite",
    "stage_fits",
    "superlinear_stages",
    "verdicts",
    "write_section",
]
