"""Screenshots of a playback page with headless Chromium (for tests and ``docs/playback.png``).

WebGL renders here without a GPU: with ``--disable-gpu`` Chromium falls back to its software
(SwiftShader) WebGL, no extra flag needed. Every network feature is switched off, so the page
must be self-contained; a throw-away profile keeps runs independent.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from paintopt.exceptions import PaintoptError

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
HEADLESS_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
)


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable on PATH, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(
    page: Path | str,
    png: Path | str,
    *,
    t: float | None = None,
    size: tuple[int, int] = (800, 600),
    budget_ms: int = 3000,
    timeout: float = 60.0,
) -> Path:
    """Render ``page`` to ``png``; ``t`` [s] pauses the animation there (``#t=`` fragment).

    Args:
        budget_ms: virtual time the page gets before the shot (load, replay, first frames).
    """
    exe = find_chromium()
    if exe is None:
        raise PaintoptError("chromium not found: run `scripts/setup.sh --browser` (Debian package chromium)")
    page, png = Path(page).resolve(), Path(png).resolve()
    url = page.as_uri() + (f"#t={t:g}" if t is not None else "")
    png.parent.mkdir(parents=True, exist_ok=True)
    png.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="paintopt-chromium-") as profile:
        cmd = [
            exe, *HEADLESS_FLAGS, f"--user-data-dir={profile}", f"--screenshot={png}",
            f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}", url,
        ]
        proc = subprocess.run(cmd, capture_output=True, timeout=timeout)
    if proc.returncode != 0 or not png.is_file():
        tail = proc.stderr.decode("utf-8", "replace").strip().splitlines()[-3:]
        raise PaintoptError(f"chromium failed (exit {proc.returncode}) on {url}: {' | '.join(tail)}")
    return png


def main(argv: list[str] | None = None) -> int:
    """``python -m paintopt.viz.browser PAGE PNG [--t SECONDS] [--size WxH]`` (docs/playback.png)."""
    import argparse

    p = argparse.ArgumentParser(description="screenshot a playback page with headless chromium")
    p.add_argument("page", type=Path)
    p.add_argument("png", type=Path)
    p.add_argument("--t", type=float, default=None, help="animation time to pause at [s]")
    p.add_argument("--size", default="1280x720", help="window size WxH [px]")
    a = p.parse_args(argv)
    w, h = (int(v) for v in a.size.lower().split("x"))
    print(screenshot(a.page, a.png, t=a.t, size=(w, h)))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
