"""Same-origin only: no web page but the UI's own can talk to a viser UI of the project.

A browser lets any page the user visits open a websocket to ``ws://127.0.0.1:PORT``; only the request's
``Origin`` header says which page asked, and viser (1.1) accepts every one. A foreign page could then read
the photos and press the UI's buttons ("Add brick", "Export"). A page on a DNS-rebinding name (the
attacker's host name, re-pointed to 127.0.0.1) even sends a matching ``Origin``, but with the attacker's
name in ``Host``. So every request the server receives, HTTP or websocket upgrade, is answered
``403 Forbidden`` before viser sees it, unless

- ``Host`` is ``NAME:PORT``, PORT being the port the server is bound to and NAME one it serves:
  ``127.0.0.1``, ``localhost``, ``[::1]``, the bind host (``--host``) and, for a wildcard bind
  (``0.0.0.0``, ``::``), the address the connection arrived on and this machine's host name;
- and ``Origin`` is absent (a client that is not a browser: browsers always send it) or is
  ``http://NAME:PORT`` for such a NAME and PORT.

A tunnel must keep the port (``ssh -L 8090:127.0.0.1:8090``): a page at another port is another origin.

How: viser starts its server with ``websockets.asyncio.server.serve(ws_handler, host, port,
process_request=...)`` (in ``viser.infra._infra``). :func:`install` replaces that ``serve`` with one that,
for viser's handler only, puts :func:`refusal`'s check in front of viser's own ``process_request``; other
users of websockets in the process are passed through unchanged. :mod:`viewers.viser_helpers`, which every
UI imports before it starts its server, calls :func:`install`; it is idempotent::

    from viewers import origin_guard
    origin_guard.install()                           # before viser.ViserServer(...)
    origin_guard.refusal(["localhost:8090"], ["http://evil.example"], port=8090, names={"localhost"})
    # -> "Origin 'http://evil.example' is not this server's page"
"""

from __future__ import annotations

import http
import logging
import socket
from typing import Sequence
from urllib.parse import urlsplit

LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
"""Names every server answers to (IPv6 literals without their brackets, lower case)."""
WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::"})

_log = logging.getLogger(__name__)
_VISER_MODULE = "viser.infra._infra"


def served_names(bind_host: str | None, local_address: str | None = None) -> set[str]:
    """The host names a server bound to ``bind_host`` answers to (see the module docstring).

    ``local_address``: the address a connection arrived on, served only for a wildcard bind.
    """
    names = set(LOOPBACK_NAMES)
    host = (bind_host or "").strip("[]").lower()
    if host in WILDCARD_HOSTS:
        names.add(socket.gethostname().lower())
        if local_address:
            local = local_address.lower()
            names |= {local, local.removeprefix("::ffff:")}  # an IPv4 client of a dual-stack socket
    else:
        names.add(host)
    return names


def _name_port(netloc: str) -> tuple[str, int] | None:
    """(lower-case host name without brackets, port; 80 when absent) of ``NAME[:PORT]``, or None if malformed."""
    try:
        parts = urlsplit("//" + netloc)
        port = parts.port
    except ValueError:
        return None
    if not parts.hostname or parts.username is not None or parts.password is not None or parts.path:
        return None
    return parts.hostname, 80 if port is None else port


def refusal(hosts: Sequence[str], origins: Sequence[str], *, port: int, names: set[str]) -> str | None:
    """Why a request must be refused, or None when it comes from the server's own page (or no browser).

    Args:
        hosts: the request's ``Host`` header values (exactly one is required).
        origins: its ``Origin`` header values (none, or exactly one).
        port: the port the server is bound to.
        names: the host names it serves (:func:`served_names`).
    """
    if len(hosts) != 1:
        return f"{len(hosts)} Host headers (expected one)"
    host = _name_port(hosts[0].strip())
    if host is None or host[0] not in names or host[1] != port:
        return f"Host {hosts[0]!r} is not this server (DNS rebinding?)"
    if not origins:
        return None
    if len(origins) != 1:
        return f"{len(origins)} Origin headers (expected one)"
    origin = origins[0].strip()
    scheme, _, netloc = origin.partition("://")
    page = _name_port(netloc) if scheme.lower() == "http" else None
    if page is None or page[0] not in names or page[1] != port:
        return f"Origin {origin!r} is not this server's page"
    return None


def _guard(bind_host, inner):
    """A websockets ``process_request`` that answers 403 to what :func:`refusal` refuses, else calls ``inner``."""

    def process_request(connection, request):
        local = connection.local_address  # (address, port) or (address, port, flowinfo, scope_id)
        why = refusal(request.headers.get_all("Host"), request.headers.get_all("Origin"), port=local[1],
                      names=served_names(bind_host, str(local[0])))
        if why is not None:
            _log.warning("refused a request to %s from %s: %s", request.path, connection.remote_address[0], why)
            return connection.respond(http.HTTPStatus.FORBIDDEN, f"refused: {why}\n")
        return inner(connection, request) if inner is not None else None

    return process_request


def install() -> None:
    """Put the same-origin check in front of every viser server started from now on (idempotent)."""
    import websockets.asyncio.server as ws_server

    if getattr(ws_server.serve, "_origin_guarded", False):
        return
    real_serve = ws_server.serve

    def serve(handler, host=None, port=None, **kwargs):
        if getattr(handler, "__module__", None) == _VISER_MODULE:
            kwargs["process_request"] = _guard(host, kwargs.get("process_request"))
        return real_serve(handler, host, port, **kwargs)

    serve._origin_guarded = True  # type: ignore[attr-defined]
    serve.__doc__ = f"{real_serve.__doc__ or ''}\n\n(viser's handler gets viewers.origin_guard's check.)"
    ws_server.serve = serve
