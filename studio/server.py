"""Serve the studio: bind, tell the address with its token, serve until Ctrl-C."""

from __future__ import annotations

import ipaddress
import logging
import secrets
import socket
from dataclasses import dataclass
from pathlib import Path

from reach.core.fileio import read_json_object
from reach.dataset.manifest import MANIFEST_FILE
from reach.studio.app import create_app
from reach.studio.catalogue import Catalogue
from reach.studio.datasets import DatasetView

log = logging.getLogger(__name__)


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


def build(sessions, model_path=None, dataset_path=None, by: str = "", token: str | None = None):
    """(app, token, catalogue): everything the server needs, before anything listens."""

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
    return create_app(catalogue, token, by, model=model, dataset=dataset), token, catalogue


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

        config = uvicorn.Config(self.app, log_level="warning", lifespan="off", access_log=False)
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
    app, token, _ = build(sessions, model_path, dataset_path, by)
    if not is_loopback(host):
        log.warning(f"serving on {host}, reachable from other machines; anyone with the token can edit labels")
    studio = Studio(app, token, bind(host, port), host)
    log.info(studio.url)
    return studio
