"""Serve the studio: bind, tell the address with its token, serve until Ctrl-C."""

from __future__ import annotations

import ipaddress
import logging
import secrets
import socket
from dataclasses import dataclass
from pathlib import Path

from reach.core.errors import ReachError
from reach.core.fileio import read_json_object
from reach.dataset.manifest import MANIFEST_FILE
from reach.studio.app import create_app
from reach.studio.catalogue import Catalogue
from reach.studio.datasets import DatasetView

log = logging.getLogger(__name__)

# Each request must arrive whole (head and body) this long after the connection opened or the
# last response ended; uvicorn itself only closes connections left idle after a response.
REQUEST_TIMEOUT_S = 10.0


def timed_protocol():
    """uvicorn's h11 protocol with a deadline for each request to arrive: a connection that
    sends nothing, or a request head or body that trickles in (a few bytes at a time, so that
    no idle timer ever fires), is closed after REQUEST_TIMEOUT_S. A request that arrived whole
    is never cut, however long the studio takes to answer it."""
    from uvicorn.protocols.http.h11_impl import H11Protocol  # uvicorn: only once a server starts

    class TimedH11Protocol(H11Protocol):
        def connection_made(self, transport):
            self._deadline = None
            super().connection_made(transport)
            self._arm()

        def _arm(self):
            if self._deadline is not None:
                self._deadline.cancel()
            self._deadline = self.loop.call_later(REQUEST_TIMEOUT_S, self._deadline_passed)

        def on_response_complete(self):
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()  # the next request on this connection gets its own deadline

        def _deadline_passed(self):
            self._deadline = None
            cycle = self.cycle
            if cycle is not None and not cycle.response_complete and (not cycle.more_body or cycle.response_started):
                return  # the request arrived whole: it is being answered
            if not self.transport.is_closing():
                self.transport.close()

        def connection_lost(self, exc):
            if self._deadline is not None:
                self._deadline.cancel()
                self._deadline = None
            super().connection_lost(exc)

    return TimedH11Protocol


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(128)
    return sock


def check_host(host: str) -> str:
    """The --host to listen on; an empty one (which binds every interface, unsaid) is refused."""
    if not isinstance(host, str) or not host.strip():
        raise ReachError("--host must name an address (127.0.0.1 for this machine only); an empty one "
                         "would listen on every interface")
    return host.strip()


def build(sessions, model_path=None, dataset_path=None, by: str = "", token: str | None = None,
          host: str = "127.0.0.1"):
    """(app, token, catalogue): everything the server needs, before anything listens. `host` is
    the address it will listen on (the Host headers it answers follow from it)."""
    host = check_host(host)

    catalogue = Catalogue(sessions)
    model = dataset = None
    if model_path is not None:

        from reach.model.generate import load_model  # torch: only once a model is opened
        model = load_model(model_path)
        model.path = Path(model_path)
        if dataset_path is None:
            run = Path(model_path) if Path(model_path).is_dir() else Path(model_path).parent
            config = run / "config.json"
            if config.is_file():

                trained_on = read_json_object(config).get("dataset")
                if trained_on and (Path(trained_on) / MANIFEST_FILE).is_file():
                    dataset_path = trained_on
    if dataset_path is not None:

        dataset = DatasetView(dataset_path)
    token = token or secrets.token_urlsafe(24)
    return create_app(catalogue, token, by, model=model, dataset=dataset, host=host), token, catalogue


@dataclass
class Studio:
    """A studio bound to its socket, not serving yet: `url` (with the token every request
    needs) is known, so the command can print it before `serve()` blocks."""

    app: object
    token: str
    sock: socket.socket
    host: str

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def url(self) -> str:
        host = self.host
        shown = "localhost" if host in ("127.0.0.1", "localhost") else (f"[{host}]" if ":" in host else host)
        return f"http://{shown}:{self.port}/?token={self.token}"

    def serve(self) -> None:
        """Serve until Ctrl-C, then close the socket and say so to this module's logger."""
        import uvicorn

        config = uvicorn.Config(self.app, log_level="warning", lifespan="off", access_log=False,
                                http=timed_protocol())
        server = uvicorn.Server(config)
        try:
            server.run(sockets=[self.sock])
        except KeyboardInterrupt:  # uvicorn shuts down gracefully, then passes Ctrl-C on
            pass
        finally:
            self.sock.close()
        log.info("studio stopped")


def open_studio(sessions, model_path=None, dataset_path=None, host: str = "127.0.0.1", port: int = 0,
                by: str = "") -> Studio:
    """The studio for `sessions`, bound to HOST:PORT (0: any free port). Its address goes to
    this module's logger, with a warning first where HOST is reachable from other machines."""
    host = check_host(host)
    app, token, _ = build(sessions, model_path, dataset_path, by, host=host)
    if not is_loopback(host):
        log.warning(f"serving on {host}, reachable from other machines; anyone with the token can edit labels")
    studio = Studio(app, token, bind(host, port), host)
    log.info(studio.url)
    return studio
