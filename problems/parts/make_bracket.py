"""Generate ``bracket.stl`` (GENERATED data, not a scanned or CAD part): an L bracket.

An L profile in the x-z plane -- a base plate 0.30 m long and 15 mm thick with a 15 mm flange
rising to 40 mm at +x -- extruded 0.20 m along y. Closed, triangles counter-clockwise seen from
outside, units metres, resting on z = 0. Run: ``.venv/bin/python problems/parts/make_bracket.py``.
"""

from pathlib import Path

import numpy as np

PROFILE = np.array(  # (x, z), counter-clockwise with x right and z up
    [(-0.15, 0.0), (0.135, 0.0), (0.15, 0.0), (0.15, 0.04), (0.135, 0.04), (0.135, 0.015), (-0.15, 0.015)]
)
CAP = [(0, 1, 5), (0, 5, 6), (5, 1, 2), (5, 2, 3), (5, 3, 4)]  # no T-junction at vertex 5
HALF_Y = 0.10


def bracket() -> tuple[np.ndarray, np.ndarray]:
    n = len(PROFILE)
    v = np.array([(x, y, z) for y in (-HALF_Y, HALF_Y) for x, z in PROFILE])  # front: 0..n-1, back: n..2n-1
    tris: list[tuple[tuple[int, int, int], np.ndarray]] = []
    for a, b, c in CAP:
        tris.append(((a, b, c), np.array([0, -1.0, 0])))
        tris.append(((a + n, b + n, c + n), np.array([0, 1.0, 0])))
    for i in range(n):
        j = (i + 1) % n
        dx, dz = PROFILE[j] - PROFILE[i]
        out = np.array([dz, 0.0, -dx])  # outward for a counter-clockwise profile
        tris.append(((i, j, j + n), out))
        tris.append(((i, j + n, i + n), out))
    faces = []
    for (a, b, c), want in tris:
        nrm = np.cross(v[b] - v[a], v[c] - v[a])
        faces.append((a, b, c) if nrm @ want > 0 else (a, c, b))
    return v, np.array(faces)


def write_stl(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    lines = ["solid bracket"]
    for a, b, c in f:
        nrm = np.cross(v[b] - v[a], v[c] - v[a])
        nrm /= np.linalg.norm(nrm)
        lines += [f"  facet normal {nrm[0]:.6f} {nrm[1]:.6f} {nrm[2]:.6f}", "    outer loop"]
        lines += [f"      vertex {v[k][0]:.6f} {v[k][1]:.6f} {v[k][2]:.6f}" for k in (a, b, c)]
        lines += ["    endloop", "  endfacet"]
    path.write_text("\n".join(lines + ["endsolid bracket"]) + "\n", encoding="ascii")


if __name__ == "__main__":
    out = Path(__file__).with_name("bracket.stl")
    write_stl(out, *bracket())
    print(f"wrote {out}")
