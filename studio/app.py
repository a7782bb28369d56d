"""The studio's web application (Starlette): the page, its static files and a JSON API.

Why Starlette: a small, maintained ASGI toolkit with a test client, served by uvicorn; the
studio needs routing, static files and streaming bodies, not a full framework.

Every data route needs the session token, compared in constant time, as
`Authorization: Bearer TOKEN` only (requests without it get 403), so another site open in the
same browser cannot read or post anything (no cross-site request forgery). The page shell and
its static files hold no data and are served without it. The page reads the token from the
address reach studio printed (`/?token=TOKEN`), keeps it in the tab's sessionStorage and takes
it out of the address bar; it is never put in a cookie (cookies ignore ports: every other web
server on localhost would receive it).

Every response carries `Referrer-Policy: no-referrer`. A request whose Host header is not one
the studio serves (localhost, an IP address, or the --host name) gets 421: a page of another
site whose name was re-pointed at 127.0.0.1 (DNS rebinding) reaches nothing. Bodies over
MAX_BODY_BYTES get 413; JSON too deeply nested or with numbers too long to parse gets 400. Take
keys are looked up in the catalogue; no path or parameter reaches the file system.

API (JSON unless said):
  GET  /api/info                       sessions, who edits, model and dataset if given
  GET  /api/takes                      every take: id, status, frames, version, label, quality
  GET  /api/takes/{id}                 one take
  GET  /api/takes/{id}/frames?start=N  the frames, binary (studio.catalogue's format)
  POST /api/takes/{id}/label           {"version": V, field: value...}: 200 with the new take,
                                       409 {"error", "current"} when V is stale, 400 bad field,
                                       423 while the take is being recorded
  GET  /api/dataset                    the dataset's takes by split and its card (--dataset)
  GET  /api/dataset/takes/{i}/frames   one dataset take, binary (body frame)
  POST /api/generate                   {"pick": [x,y,z], "place": [x,y,z], "n": N, "seed": S}:
                                       samples and the nearest real takes, binary (--model)
"""

from __future__ import annotations

import hmac
import ipaddress
import json
from importlib import resources
from pathlib import Path

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import FileResponse, Response
from starlette.routing import Route

from reach.core.errors import ReachError
from reach.core.skeleton import FEET, HAND_LEFT, HAND_RIGHT, JOINT_NAMES, PARENTS
from reach.studio import edits
from reach.studio.catalogue import Catalogue, UnknownTake
from reach.studio.generation import generate_message, parse_request

MAX_BODY_BYTES = 64 * 1024
STATIC_TYPES = {".js": "text/javascript", ".css": "text/css", ".html": "text/html",
                ".txt": "text/plain", ".svg": "image/svg+xml", ".png": "image/png"}


def static_root() -> Path:
    return Path(str(resources.files("reach.studio") / "static"))


def _inline_script_hashes() -> str:
    """CSP hashes of the page's inline scripts (its import map only): nothing else inline runs."""
    import base64
    import hashlib
    import re

    html = (static_root() / "index.html").read_text(encoding="utf-8")
    blocks = re.findall(r"<script type=\"importmap\">(.*?)</script>", html, flags=re.S)
    return " ".join(f"'sha256-{base64.b64encode(hashlib.sha256(b.encode()).digest()).decode()}'"
                    for b in blocks)


def host_name(header: str) -> str:
    """The name part of a Host header ("localhost:8000" -> "localhost", "[::1]:80" -> "::1")."""
    header = header.strip().lower()
    if header.startswith("["):
        return header[1:header.find("]")] if "]" in header else ""
    return header.rpartition(":")[0] if header.count(":") == 1 else header


def serves_host(name: str, host: str) -> bool:
    """Whether a request for Host `name` is one for this studio listening on `host`: localhost,
    an IP address (a name re-pointed by DNS rebinding is neither), or the --host name itself."""
    if not name:
        return False
    if name in ("localhost", host.strip().strip("[]").lower()):
        return True
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


class _Guard:
    """ASGI middleware: 421 for a Host the studio does not serve; Referrer-Policy: no-referrer
    on every response."""

    def __init__(self, app, host: str):
        self.app, self.host = app, host

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        name = host_name(headers.get(b"host", b"").decode("latin-1"))
        if not serves_host(name, self.host):
            response = Response(f"421: this studio does not serve the host {name!r:.80}", status_code=421,
                                media_type="text/plain", headers={"referrer-policy": "no-referrer"})
            return await response(scope, receive, send)

        async def send_with_policy(message):
            if message["type"] == "http.response.start":
                message = {**message, "headers": [*message.get("headers", []), (b"referrer-policy", b"no-referrer")]}
            await send(message)

        return await self.app(scope, receive, send_with_policy)


def _parse_json(body: bytes):
    """The request body as JSON, or None when it is not JSON the studio can read: not UTF-8,
    invalid, nested too deeply (RecursionError) or a number too long (ValueError)."""
    try:
        return json.loads(body.decode("utf-8") or "null")
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None


class _TooLarge(Exception):
    pass


async def _read_body(request: Request) -> bytes:
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > MAX_BODY_BYTES:
        raise _TooLarge
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > MAX_BODY_BYTES:
            raise _TooLarge
        chunks.append(chunk)
    return b"".join(chunks)


def _json(obj, status: int = 200) -> Response:
    return Response(json.dumps(obj, allow_nan=False), status_code=status, media_type="application/json")


def create_app(catalogue: Catalogue, token: str, by: str, model=None, dataset=None,
               host: str = "127.0.0.1") -> Starlette:
    """The studio app over the open sessions. `model` is a loaded ReachModel (or None),
    `dataset` a studio.datasets.DatasetView (or None), `host` the address it listens on."""

    secret = token.encode()

    def _ok(candidate: str | None) -> bool:
        return candidate is not None and hmac.compare_digest(candidate.encode(), secret)

    def _bearer(request: Request) -> str | None:
        auth = request.headers.get("authorization", "")
        return auth[7:].strip() if auth[:7].lower() == "bearer " else None

    def api(handler):
        """Token check, then the handler in a worker thread (reading takes and writing labels
        blocks), with its body read first (size-limited) and its errors mapped to statuses."""
        async def wrapped(request: Request):
            if not _ok(_bearer(request)):
                return _json({"error": "missing or wrong token"}, 403)
            try:
                body = await _read_body(request) if request.method == "POST" else b""
                return await run_in_threadpool(handler, request, body)
            except _TooLarge:
                return _json({"error": f"request body over {MAX_BODY_BYTES} bytes"}, 413)
            except UnknownTake as exc:
                return _json({"error": str(exc)}, 404)
            except edits.EditRefused as exc:
                return _json({"error": str(exc), "current": exc.current}, exc.status)
            except ReachError as exc:
                return _json({"error": str(exc)}, 400)
        return wrapped

    async def page(request: Request):
        # The shell only: no data, and no token needed (the page's script reads the token from
        # the address and sends it on every data request).
        response = FileResponse(static_root() / "index.html", media_type="text/html")
        response.headers["cache-control"] = "no-store"
        response.headers["content-security-policy"] = (
            f"default-src 'self'; img-src 'self' data: blob:; style-src 'self'; "
            f"script-src 'self' {_inline_script_hashes()}; connect-src 'self'; object-src 'none'; "
            "base-uri 'none'; frame-ancestors 'none'")
        response.headers["x-content-type-options"] = "nosniff"
        return response

    async def static(request: Request):
        root = static_root().resolve()
        wanted = request.path_params["name"]
        path = (root / wanted).resolve()
        if root not in path.parents or not path.is_file():
            return Response("404", status_code=404, media_type="text/plain")
        response = FileResponse(path, media_type=STATIC_TYPES.get(path.suffix, "application/octet-stream"))
        response.headers["x-content-type-options"] = "nosniff"
        return response

    @api
    def info(request: Request, body: bytes):

        return _json({
            "joint_names": list(JOINT_NAMES), "parents": [int(p) for p in PARENTS],
            "hands": {"left": HAND_LEFT, "right": HAND_RIGHT}, "feet": list(FEET),
            "sessions": {k: str(o.session.root) for k, o in catalogue.sessions.items()},
            "by": by,
            "model": None if model is None else {"path": str(model.path), "frames": model.frames},
            "dataset": None if dataset is None else {"path": str(dataset.root), "takes": len(dataset)},
        })

    @api
    def takes(request: Request, body: bytes):
        return _json({"takes": catalogue.takes()})

    @api
    def take(request: Request, body: bytes):
        return _json(catalogue.take(request.path_params["key"]))

    @api
    def frames(request: Request, body: bytes):
        try:
            start = int(request.query_params.get("start", "0"))
        except ValueError:
            return _json({"error": "start must be a whole number"}, 400)
        data = catalogue.frames(request.path_params["key"], start=max(start, 0))
        return Response(data, media_type="application/octet-stream", headers={"cache-control": "no-store"})

    @api
    def label(request: Request, body: bytes):
        fields = _parse_json(body)
        if not isinstance(fields, dict):
            return _json({"error": "the body must be a JSON object"}, 400)
        session, take_id, path = catalogue.resolve(request.path_params["key"])
        edits.apply_edit(session, take_id, path, fields, by=by)
        return _json(catalogue.take(request.path_params["key"]))

    @api
    def dataset_index(request: Request, body: bytes):
        if dataset is None:
            return _json({"error": "no dataset open (reach studio --dataset DATASET)"}, 404)
        return _json(dataset.index())

    @api
    def dataset_frames(request: Request, body: bytes):
        if dataset is None:
            return _json({"error": "no dataset open (reach studio --dataset DATASET)"}, 404)
        try:
            i = int(request.path_params["index"])
        except ValueError:
            return _json({"error": "a dataset take is named by its row number"}, 404)
        return Response(dataset.frames(i), media_type="application/octet-stream")

    @api
    def generate(request: Request, body: bytes):
        if model is None:
            return _json({"error": "no model open (reach studio --model RUN)"}, 404)

        req = _parse_json(body)
        if not isinstance(req, dict):
            return _json({"error": "the body must be a JSON object"}, 400)
        goal, n, seed = parse_request(req)
        return Response(generate_message(model, dataset, goal, n, seed),
                        media_type="application/octet-stream")

    routes = [
        Route("/", page),
        Route("/static/{name:path}", static),
        Route("/api/info", info),
        Route("/api/takes", takes),
        Route("/api/takes/{key:path}/frames", frames),
        Route("/api/takes/{key:path}/label", label, methods=["POST"]),
        Route("/api/takes/{key:path}", take),
        Route("/api/dataset", dataset_index),
        Route("/api/dataset/takes/{index}/frames", dataset_frames),
        Route("/api/generate", generate, methods=["POST"]),
    ]
    return Starlette(routes=routes, middleware=[Middleware(_Guard, host=host)])


__all__ = ["create_app", "MAX_BODY_BYTES", "static_root"]
