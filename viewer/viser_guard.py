"""Who may reach the Viser viewer, and who may drive the run from it.

Viser serves its page and its websocket on one port and has no hook for the handshake, so
`guarded_server` puts one in while the server starts: it wraps the `websockets` serve call Viser
makes, and every HTTP request and websocket handshake then passes `ViewerGuard.check` first.

- The Host header must name this machine as the page's address did (loopback names, and, when the
  viewer is bound beyond loopback, IP literals and this host's own names) with the viewer's port: a
  page on another site whose name was re-pointed at 127.0.0.1 (DNS rebinding) is refused.
- A handshake with an Origin header (every browser sends one) must come from the viewer's own
  page, by the same rule: a web page elsewhere, open in the operator's browser, cannot reach the
  loopback viewer. Clients that send no Origin (scripts, the stand-in browser) are not browsers a
  foreign page can steer, so they may watch.
- With control on, the page's buttons act only for a connection whose websocket path carries the
  run's random token: the page at `http://HOST:PORT/<token>` (printed at start) opens its websocket
  at that path. `control_granted()` says, inside a connection's own callbacks, whether it did.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import hmac
import http
import ipaddress
import secrets
import socket
import threading
from collections.abc import Callable, Iterator
from typing import Any
from urllib.parse import urlsplit

from twin.errors import TwinError

LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
_GRANTED: contextvars.ContextVar[bool] = contextvars.ContextVar("viewer_control_granted", default=False)
_PATCH_LOCK = threading.Lock()


def is_loopback(host: str) -> bool:
    """Whether binding `host` keeps the viewer on this machine (127.0.0.1, localhost, ::1)."""
    host = host.strip().strip("[]").lower()
    if host in LOOPBACK_NAMES:
        return True
    with contextlib.suppress(ValueError):
        return ipaddress.ip_address(host).is_loopback
    return False


def check_bind_host(host: str, allow_remote: bool, flag: str = "--viewer-allow-remote") -> str | None:
    """Refuse a viewer bound beyond loopback unless `allow_remote`; with it, return the warning to
    print (anyone on the network can then watch the run, and with the token drive it)."""
    if is_loopback(host):
        return None
    if not allow_remote:
        raise TwinError(f"--viewer-host {host}: binds beyond loopback (anyone on the network could watch "
                        f"the run); add {flag} to allow it, or use 127.0.0.1")
    return (f"warning: the viewer listens on {host}, beyond loopback: anyone who can reach this "
            f"machine can watch the run")


def control_granted() -> bool:
    """True inside the callbacks of a connection whose handshake carried the run's token."""
    return _GRANTED.get()


def _host_and_port(authority: str) -> tuple[str, int | None]:
    parts = urlsplit(f"//{authority}")
    try:
        return (parts.hostname or "").lower(), parts.port
    except ValueError:  # a port that is not a number
        return "", -1


def _upgrade(request: Any) -> bool:
    """Whether the request is a websocket handshake (not a request for the page)."""
    return any(value.lower() == "websocket" for value in request.headers.get_all("Upgrade"))


@dataclasses.dataclass
class ViewerGuard:
    """The viewer's checks (see the module docstring). `token` None: no control through the page."""

    bind_host: str = "127.0.0.1"
    token: str | None = None
    refused: int = 0  # requests and handshakes refused so far

    @classmethod
    def for_run(cls, bind_host: str, control: bool) -> ViewerGuard:
        """A guard with a fresh random token when the page may drive the run."""
        return cls(bind_host=bind_host, token=secrets.token_urlsafe(18) if control else None)

    def page_path(self) -> str:
        """The path of the page whose buttons act: "/<token>", or "/" without control."""
        return f"/{self.token}" if self.token else "/"

    def _known_name(self, name: str) -> bool:
        if name in LOOPBACK_NAMES:
            return True
        if is_loopback(self.bind_host):
            return False
        with contextlib.suppress(ValueError):
            ipaddress.ip_address(name)
            return True  # an address typed as digits: no name a foreign site could re-point
        own = {socket.gethostname().lower(), socket.getfqdn().lower(), self.bind_host.lower()}
        return name in own

    def _same_site(self, authority: str, port: int, default_port: int) -> bool:
        name, given = _host_and_port(authority)
        return bool(name) and self._known_name(name) and (default_port if given is None else given) == port

    def _token_in(self, path: str) -> bool:
        if self.token is None:
            return False
        given = path.partition("?")[0].rstrip("/")
        return hmac.compare_digest(given.encode(), f"/{self.token}".encode())

    def check(self, connection: Any, request: Any) -> Any:
        """websockets' process_request: a Response refusing the request, or None to go on."""
        port = int(connection.local_address[1])
        hosts = request.headers.get_all("Host")
        host = hosts[0] if len(hosts) == 1 else ", ".join(hosts)
        if len(hosts) != 1 or not self._same_site(host, port, 80):
            return self._refuse(connection, f"unknown Host {host!r}")
        origins = request.headers.get_all("Origin")
        if len(origins) > 1:
            return self._refuse(connection, f"several Origins {origins!r}")
        origin = origins[0] if origins else None
        if origin is not None and _upgrade(request):
            parts = urlsplit(origin)
            default = 443 if parts.scheme == "https" else 80
            if parts.scheme not in ("http", "https") or not self._same_site(parts.netloc, port, default):
                return self._refuse(connection, f"foreign Origin {origin!r}")
        return None

    def _refuse(self, connection: Any, why: str) -> Any:
        self.refused += 1
        return connection.respond(http.HTTPStatus.FORBIDDEN, f"twin viewer: {why} refused\n")

    def wrap(self, process_request: Callable | None) -> Callable:
        """Viser's own process_request (its page) behind the checks; the token's path serves the
        page as "/" does."""

        def guarded(connection: Any, request: Any) -> Any:
            refusal = self.check(connection, request)
            if refusal is not None:
                return refusal
            if self._token_in(request.path) and not _upgrade(request):
                request = dataclasses.replace(request, path="/")
            return None if process_request is None else process_request(connection, request)

        return guarded

    def wrap_handler(self, handler: Callable) -> Callable:
        """Viser's connection handler, run with control granted when the handshake had the token
        (asyncio copies the flag into every task the connection starts)."""

        async def guarded(connection: Any) -> None:
            _GRANTED.set(self._token_in(connection.request.path))
            await handler(connection)

        return guarded


@contextlib.contextmanager
def guarded_server(guard: ViewerGuard) -> Iterator[None]:
    """While the block runs (around `viser.ViserServer(...)`, which returns once it listens), the
    websockets server it starts gets `guard` in front of its handler and page. Raises TwinError when
    Viser started its server some other way (an unguarded viewer must not run)."""
    import websockets.asyncio.server as ws_server

    original = ws_server.serve
    calls = []

    def serve(handler: Callable, *args: Any, **kwargs: Any) -> Any:
        calls.append(handler)
        kwargs["process_request"] = guard.wrap(kwargs.get("process_request"))
        return original(guard.wrap_handler(handler), *args, **kwargs)

    with _PATCH_LOCK:
        ws_server.serve = serve
        try:
            yield
        finally:
            ws_server.serve = original
    if not calls:
        raise TwinError("viser viewer: could not put the handshake checks in front of Viser's server "
                        "(Viser no longer starts it through websockets.asyncio.server.serve)")
