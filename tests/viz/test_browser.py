"""Render ``playback.html`` in headless Chromium and look at the pixels.

The page is written with test colours (magenta robot, green part, opaque yellow spray cone) so
each can be counted. Two shots paused at different animation times must both show robot and
part, and differ in the arm's pixels; the cone shows only in the shot where the gun sprays; a
third shot without the fragment checks that the embedded animation plays on its own.
"""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.viz.browser import find_chromium, screenshot
from paintopt.viz.meshcat_scene import SceneStyle
from paintopt.viz.playback import write_playback_html

pytestmark = [
    pytest.mark.browser,
    pytest.mark.slow,
    pytest.mark.skipif(
        find_chromium() is None, reason="chromium not installed (scripts/setup.sh --browser installs it)"
    ),
]

STYLE = SceneStyle(
    robot_color=(1.0, 0.0, 1.0),
    mesh_colors={"ground": (0.5, 0.5, 0.5), "table": (0.5, 0.5, 0.5), "part": (0.0, 1.0, 0.0)},
    cloud_point_size=0.001,
    n_normals=0,
    cone_color=(1.0, 1.0, 0.0),
    cone_opacity=1.0,
    spray_path_color=(0.5, 0.5, 0.5),
)


def masks(png):
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    arm = (r > g + 60) & (b > g + 60) & (abs(r - b) < 60)
    part = (g > r + 60) & (g > b + 60)
    cone = (r > b + 60) & (g > b + 60) & (abs(r - g) < 60)
    return arm, part, cone


def test_page_draws_robot_and_part_and_arm_moves(
    tmp_path, viz_robot, viz_meshes, viz_cloud, viz_tool_path, viz_trajectory
):
    page = write_playback_html(
        tmp_path / "playback.html", viz_robot, viz_meshes, viz_cloud, viz_tool_path, viz_trajectory, style=STYLE
    )
    t_idle, t_spray = 0.2, 1.5  # spraying between 1 s and 2 s (see conftest)
    # small window: software WebGL renders a playing page frame by frame (costly on 2 cores)
    size = (400, 300)
    shots = [screenshot(page, tmp_path / f"t{t}.png", t=t, size=size, budget_ms=1000) for t in (t_idle, t_spray)]
    (r0, p0, c0), (r1, p1, c1) = (masks(s) for s in shots)
    n = r0.size
    for rob, part in ((r0, p0), (r1, p1)):
        assert rob.sum() > 0.003 * n, f"robot not drawn ({rob.sum()} px)"
        assert part.sum() > 0.003 * n, f"part not drawn ({part.sum()} px)"
    # the arm moved: many robot pixels are robot in one shot only
    assert (r0 ^ r1).sum() > 0.3 * min(r0.sum(), r1.sum())
    # the part did not move
    assert (p0 ^ p1).sum() < 0.3 * p0.sum()
    # spray cone only while spraying
    assert c0.sum() < 5 and c1.sum() > 25, (c0.sum(), c1.sum())
    # without a fragment the animation plays by itself: after 2.5 s of (virtual) time the arm
    # is far from its start pose
    ra, pa, _ = masks(screenshot(page, tmp_path / "autoplay.png", size=size, budget_ms=2500))
    assert pa.sum() > 0.003 * n and ra.sum() > 0.003 * n
    assert (r0 ^ ra).sum() > 0.3 * min(r0.sum(), ra.sum())


def test_cloud_shows_the_film_so_far(tmp_path, viz_robot, viz_meshes, viz_cloud, viz_trajectory):
    # left half of the panel painted at 1.2 s, right half at 1.8 s: red (unpainted) points on the
    # whole panel before, on the right half between, none after (but the legend's swatch)
    from paintopt.paint.history import FilmHistory
    from paintopt.viz.meshcat_scene import FilmThickness

    pts = viz_cloud.points
    t_p = np.where(pts[:, 0] < 0.55, 1.2, 1.8)
    hist = FilmHistory(levels=(0.25, 0.5, 0.75, 0.995), times=np.stack([t_p + 0.05 * k for k in range(1, 5)], 1),
                       painted=t_p, painted_um=0.5)
    film = FilmThickness(pts, np.full(len(pts), 50.0), target=50.0, history=hist)
    style = SceneStyle(robot_color=(1.0, 0.0, 1.0), mesh_colors=STYLE.mesh_colors, cloud_point_size=0.02,
                       n_normals=0, cone_opacity=0.0, unpainted_color=(1.0, 0.0, 0.0))
    page = write_playback_html(tmp_path / "playback.html", viz_robot, viz_meshes, viz_cloud, None, viz_trajectory,
                               thickness=film, style=style)
    red = []
    for t in (0.5, 1.5, 2.5):
        from PIL import Image

        shot = screenshot(page, tmp_path / f"film{t}.png", t=t, size=(400, 300), budget_ms=1000)
        a = np.asarray(Image.open(shot).convert("RGB")).astype(int)
        red.append(int(((a[..., 0] > 200) & (a[..., 1] < 60) & (a[..., 2] < 60)).sum()))
    swatch = 10 * 10
    assert red[0] > 4 * swatch, red
    assert 0.25 * (red[0] - swatch) < red[1] - swatch < 0.75 * (red[0] - swatch), red
    assert red[2] <= 1.5 * swatch, red
