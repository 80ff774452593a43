"""The HTTP client: the same methods and results as the in-process functions, against a
running ``excavator-dyn serve`` (standard library only: ``http.client``).

Streams are read as NDJSON while the service computes them; a refused request raises
:class:`~excavator_dyn.ProblemError` with the service's problem document. Closing a
stream (``cancel()``, Ctrl-C, or dropping the result) closes the connection, and the
service cancels the run.
"""
from __future__ import annotations

import http.client
import json
import time
import urllib.parse
from typing import Any, Dict, List, Optional, Tuple, Union

from ._errors import ProblemError, ServiceError
from ._results import Critical, Measurement, Run, Sweep, _columns_from_events

Request = Union[Dict[str, Any], str, bytes]

# The event that closes each kind of stream when it completes.
_CLOSING = {
    "/v1/runs": "summary",
    "/v1/modes": "static",
    "/v1/sweeps": "sweep_summary",
    "/v1/measurements": "summary",
    "/v1/critical": "critical_summary",
}


def _body(request: Request) -> bytes:
    if isinstance(request, (bytes, bytearray, memoryview)):
        return bytes(request)
    if isinstance(request, str):
        return request.encode("utf-8")
    return json.dumps(request, separators=(",", ":")).encode("utf-8")


def _error_from(status: int, headers: Any, body: bytes) -> Exception:
    """A problem document as ProblemError, anything else as ServiceError."""
    ctype = (headers.get("Content-Type") or "").lower()
    if "json" in ctype:
        try:
            doc = json.loads(body)
        except ValueError:
            doc = None
        if isinstance(doc, dict) and "title" in doc:
            doc.setdefault("status", status)
            return ProblemError(doc)
    return ServiceError(f"HTTP {status}: {body[:200]!r}", status, body)


class _HttpSource:
    """An NDJSON response body as a result's source: the events read so far, more read
    when asked for."""

    def __init__(self, conn: http.client.HTTPConnection, response: http.client.HTTPResponse,
                 closing: str) -> None:
        self._conn: Optional[http.client.HTTPConnection] = conn
        self._response = response
        self._closing = closing
        self._events: List[Dict[str, Any]] = []
        self._end: Optional[Tuple[str, Optional[bool], Optional[str]]] = None

    def _read_one(self) -> bool:
        """Read the next event; False once the body has ended."""
        if self._end is not None:
            return False
        try:
            line = self._response.readline()
        except BaseException:
            # Ctrl-C or a broken connection: the run cannot be read any more.
            self.cancel()
            raise
        if not line:
            self._finish()
            return False
        line = line.strip()
        if line:
            self._events.append(json.loads(line))
        return True

    def _finish(self) -> None:
        errors = [e for e in self._events if e.get("event") == "error"]
        last = self._events[-1] if self._events else {}
        if errors:
            self._end = ("failed", None, errors[0].get("detail"))
        elif last.get("event") == self._closing:
            verdict = last.get("verdict") if isinstance(last.get("verdict"), dict) else None
            self._end = ("completed", None if verdict is None else bool(verdict.get("passed")), None)
        else:
            self._end = ("failed", None, "the stream ended before its closing event")
        self._close()

    def _close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def get(self, index: int) -> Optional[Dict[str, Any]]:
        while len(self._events) <= index and self._read_one():
            pass
        return self._events[index] if index < len(self._events) else None

    def find(self, name: str) -> List[Dict[str, Any]]:
        return [e for e in self._events if e.get("event") == name]

    def columns(self) -> Dict[str, Optional[bytes]]:
        return _columns_from_events(self._events)

    def wait(self, timeout: Optional[float] = None) -> bool:
        while self._read_one():
            pass
        return True

    def cancel(self) -> None:
        if self._end is None:
            self._end = ("cancelled", None, None)
        self._close()

    def status(self):
        return self._end

    def __len__(self) -> int:
        return len(self._events)

    def __del__(self) -> None:
        self._close()


class Client:
    """excavator-dyn against its HTTP service at ``base_url`` (e.g.
    ``http://127.0.0.1:8080``), with the same methods and results as the module's
    functions. ``api_key`` is sent as ``Authorization: Bearer``; ``timeout`` [s] bounds
    each socket operation. A service at capacity answers 503 at once with
    ``Retry-After``: the client tries again up to ``retries`` times, waiting what the
    service asks (at most ``max_retry_wait`` s each time), then raises the 503's
    :class:`ProblemError`."""

    def __init__(self, base_url: str, api_key: Optional[str] = None,
                 timeout: Optional[float] = 300.0, retries: int = 2,
                 max_retry_wait: float = 1.0) -> None:
        parts = urllib.parse.urlsplit(base_url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"base_url must be http(s)://host[:port], got {base_url!r}")
        self.base_url = base_url.rstrip("/")
        self._https = parts.scheme == "https"
        self._host = parts.hostname
        self._port = parts.port
        self._prefix = parts.path.rstrip("/")
        self.api_key = api_key
        self.timeout = timeout
        self.retries = max(0, int(retries))
        self.max_retry_wait = max(0.0, float(max_retry_wait))

    def __repr__(self) -> str:
        return f"Client({self.base_url!r})"

    def _connection(self) -> http.client.HTTPConnection:
        cls = http.client.HTTPSConnection if self._https else http.client.HTTPConnection
        return cls(self._host, self._port, timeout=self.timeout)

    def _headers(self, accept: str, body: bool) -> Dict[str, str]:
        h = {"Accept": accept, "User-Agent": "excavator-dyn-python"}
        if body:
            h["Content-Type"] = "application/json"
        if self.api_key:
            h["Authorization"] = f"Bearer {self.api_key}"
        return h

    def _request(self, method: str, path: str, body: Optional[bytes], accept: str):
        attempt = 0
        while True:
            conn = self._connection()
            try:
                conn.request(method, self._prefix + path, body=body,
                             headers=self._headers(accept, body is not None))
                response = conn.getresponse()
            except OSError as e:
                conn.close()
                raise ServiceError(f"cannot reach {self.base_url}: {e}") from e
            if response.status < 400:
                return conn, response
            data = response.read()
            conn.close()
            if response.status == 503 and attempt < self.retries:
                attempt += 1
                time.sleep(self._retry_wait(response.headers.get("Retry-After"), attempt))
                continue
            raise _error_from(response.status, response.headers, data)

    def _retry_wait(self, header: Optional[str], attempt: int) -> float:
        try:
            asked = float(header) if header is not None else 0.05 * 2 ** attempt
        except ValueError:
            asked = 0.05 * 2 ** attempt
        return min(max(asked, 0.0), self.max_retry_wait)

    def _get_json(self, path: str) -> Any:
        conn, response = self._request("GET", path, None, "application/json")
        try:
            return json.loads(response.read())
        finally:
            conn.close()

    def _stream(self, path: str, request: Request) -> _HttpSource:
        conn, response = self._request("POST", path, _body(request), "application/x-ndjson")
        return _HttpSource(conn, response, _CLOSING[path])

    def example(self, temperature_c: float = 80.0, name: Optional[str] = None) -> Dict[str, Any]:
        """The service's embedded 16 t machine at ``temperature_c`` [°C] (its examples at
        80 and 90 °C; another temperature sets ``/model/oil/temperature_c`` of the 80 °C
        one, the same request), or the example ``name``."""
        if name is None:
            t = float(temperature_c)
            if t in (80.0, 90.0):
                name = f"excavator-16t-{int(t)}c"
            else:
                req = self._get_json("/v1/examples/excavator-16t-80c")
                req["model"]["oil"]["temperature_c"] = t
                return req
        return self._get_json("/v1/examples/" + urllib.parse.quote(name, safe=""))

    def examples(self) -> List[str]:
        """The names of the service's embedded examples."""
        return [e["name"] for e in self._get_json("/v1/examples")]

    def limits(self) -> Dict[str, Any]:
        """``GET /v1/limits``: the limits in force on the service."""
        return self._get_json("/v1/limits")

    def run(self, request: Request) -> Run:
        """``POST /v1/runs``, streamed: a :class:`Run`."""
        return Run(self._stream("/v1/runs", request))

    def modes(self, request: Request) -> Run:
        """``POST /v1/modes``: a :class:`Run` of the header events only."""
        return Run(self._stream("/v1/modes", request))

    def validate(self, request: Request) -> None:
        """``POST /v1/validate``: None when valid, else :class:`ProblemError`."""
        conn, response = self._request("POST", "/v1/validate", _body(request), "application/json")
        response.read()
        conn.close()

    def sweep(self, request: Request) -> Sweep:
        """``POST /v1/sweeps``: a :class:`Sweep` (the service picks the workers)."""
        return Sweep(self._stream("/v1/sweeps", request))

    def measure(self, request: Request) -> Measurement:
        """``POST /v1/measurements``: a :class:`Measurement`."""
        return Measurement(self._stream("/v1/measurements", request))

    def critical(self, request: Request) -> Critical:
        """``POST /v1/critical``: a :class:`Critical` study."""
        return Critical(self._stream("/v1/critical", request))
