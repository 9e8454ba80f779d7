"""The scan plot writes a PNG for a known and an unknown part."""

from __future__ import annotations

import numpy as np

from paintopt.problem import parse_problem
from paintopt.scan import make_part, scan
from paintopt.viz.plot_scan import plot_scan


def test_plot_scan_png(tmp_path):
    pr = parse_problem(
        {
            "name": "t",
            "scene": {
                "part": {"kind": "box", "size": [0.3, 0.2, 0.1], "pose": {"xyz": [0.5, 0.0, 0.3]}},
                "sensor": {"position": [0.5, -0.55, 1.05], "look_at": [0.5, 0.0, 0.33], "resolution_deg": [0.4, 0.4]},
            },
            "scan": {"crop_box": {"min": [0.25, -0.2, 0.28], "max": [0.75, 0.2, 0.5]}},
        }
    )
    c = scan(pr, rng=np.random.default_rng(0))
    for part, name in ((make_part(pr.scene.part), "known.png"), (None, "unknown.png")):
        out = plot_scan(c, tmp_path / name, part=part, title="box")
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000
