"""Meshcat's ZMQ/websocket server bound to one host only (default 127.0.0.1).

meshcat 0.3.2 binds its ZMQ socket to ``tcp://127.0.0.1`` but its tornado web server calls
``app.listen(port)`` with no address, i.e. on every interface. This server makes the web
server listen on the same host as the ZMQ socket. Run as
``python -m paintopt.viz._server [--host H]``; prints ``zmq_url=...`` and ``web_url=...`` like
meshcat's own server, then serves until killed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from typing import Any

from meshcat.servers.zmqserver import ZMQWebSocketBridge, match_web_url, match_zmq_url


class LocalBridge(ZMQWebSocketBridge):
    """A ZMQWebSocketBridge whose web server listens on ``host`` only."""

    def make_app(self) -> Any:
        app = super().make_app()
        listen = app.listen
        host = self.host

        def listen_on_host(port: int, **kwargs: Any) -> Any:
            return listen(port, address=host, **kwargs)

        app.listen = listen_on_host
        return app


def start_server(host: str = "127.0.0.1", *, timeout: float = 20.0) -> tuple[subprocess.Popen, str, str]:
    """Start the server as a child process. Returns (process, zmq_url, web_url).

    The caller owns the process (terminate it when done).
    """
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "paintopt.viz._server", "--host", host],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ),
        start_new_session=True,
    )
    assert proc.stdout is not None
    zmq_url = web_url = None
    while zmq_url is None or web_url is None:
        line = proc.stdout.readline().decode("utf-8").strip()
        if not line and proc.poll() is not None:
            raise RuntimeError(f"the meshcat server exited prematurely with code {proc.returncode}")
        if line.startswith("zmq_url="):
            zmq_url = match_zmq_url(line)
        elif line.startswith("web_url="):
            web_url = match_web_url(line)
    return proc, zmq_url, web_url


def _exit_with_parent(parent: int, period: float = 1.0) -> None:
    """Stop when the process that started us is gone (killed without cleaning up)."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(0)

    threading.Thread(target=watch, daemon=True).start()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--host", default="127.0.0.1")
    args = parser.parse_args(argv)
    _exit_with_parent(os.getppid())
    bridge = LocalBridge(host=args.host)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":  # pragma: no cover
    main()
