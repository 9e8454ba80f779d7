"""Generate ``sine_panel_frame.npy`` (GENERATED data, not a measurement).

Runs our own lidar simulator on the default sine panel (problems/default.yaml's part and table)
with the sensor of problems/real_scan.yaml and noise seed 7 (the problems use seed 0), and saves
the organized frame exactly as a driver would hand it over: (H, W, 3) float32 in the SENSOR frame
[m], NaN where a ray had no return within the range limits. real_scan.yaml reads it back through
the file path of the scan stage. Run: ``.venv/bin/python problems/scans/make_scan.py``.
"""

from pathlib import Path

import numpy as np
import yaml

from paintopt.problem import Sensor, load_problem
from paintopt.scan.lidar import simulate
from paintopt.scan.parts import scene_meshes

HERE = Path(__file__).resolve().parent
SEED = 7

if __name__ == "__main__":
    part_problem = load_problem(HERE.parent / "default.yaml")
    # the sensor keys only: the problem itself cannot load before its scan file exists
    raw = yaml.safe_load((HERE.parent / "real_scan.yaml").read_text(encoding="utf-8"))
    sensor = Sensor.model_validate(raw["scene"]["sensor"])
    frame = simulate(sensor, scene_meshes(part_problem), rng=np.random.default_rng(SEED))
    out = HERE / "sine_panel_frame.npy"
    np.save(out, frame.points.astype(np.float32))
    print(f"wrote {out}: {frame.points.shape}, {int(np.isnan(frame.ranges).sum())} no-return cells")
