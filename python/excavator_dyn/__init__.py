"""excavator-dyn in Python: how a hydraulic excavator oscillates, and how close it comes
to tipping.

The same pipeline as the ``excavator-dyn`` CLI and HTTP service (one Rust crate, no second
implementation), in process::

    import excavator_dyn as ed
    r = ed.run(ed.example(temperature_c=90))
    for ev in r.events:            # streamed as computed
        ...
    r.t, r.exact["theta3"], r.summary["stability"]["margin"]

or against a running service with the same methods and results::

    c = ed.Client("http://127.0.0.1:8080")
    r = c.run(c.example(temperature_c=90))

Requests are the service's JSON documents as dicts (``docs/request.md``); every number is
SI (angles in the request in degrees). A refused request raises :class:`ProblemError`
with its RFC 9457 problem document and the JSON pointers of its violations. The
computation runs on a thread of its own without the GIL; Ctrl-C while waiting for it
cancels it.
"""
from __future__ import annotations

import json
from typing import Any, Dict, List, Optional, Union

from . import _native
from ._errors import ProblemError, RunError, ServiceError
from ._results import CoordinateArray, Critical, Measurement, Run, Sweep, _loads
from .client import Client

__version__ = _native.__version__
SCHEMA_VERSION = _native.SCHEMA_VERSION

__all__ = [
    "Client", "CoordinateArray", "Critical", "Measurement", "ProblemError", "Run",
    "RunError", "ServiceError", "Sweep", "critical", "example", "examples", "limits",
    "measure", "modes", "run", "sweep", "validate", "SCHEMA_VERSION", "__version__",
]

Request = Union[Dict[str, Any], str, bytes]


def _body(request: Request) -> bytes:
    """A request as the bytes the CLI and the service read."""
    if isinstance(request, (bytes, bytearray, memoryview)):
        return bytes(request)
    if isinstance(request, str):
        return request.encode("utf-8")
    return json.dumps(request, separators=(",", ":")).encode("utf-8")


class _NativeSource:
    """The native stream as a result's source (events as dicts)."""

    __slots__ = ("_stream",)

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def get(self, index: int) -> Optional[Dict[str, Any]]:
        return _loads(self._stream.get(index))

    def find(self, name: str) -> List[Dict[str, Any]]:
        return [json.loads(line) for line in self._stream.find(name)]

    def columns(self) -> Dict[str, Optional[bytes]]:
        return self._stream.columns()

    def wait(self, timeout: Optional[float] = None) -> bool:
        return self._stream.wait(timeout)

    def cancel(self) -> None:
        self._stream.cancel()

    def status(self):
        return self._stream.status()

    def __len__(self) -> int:
        return len(self._stream)


def _start(kind: str, request: Request, workers: Optional[int] = None) -> Any:
    stream, problem = _native.start(kind, _body(request), workers)
    if problem is not None:
        raise ProblemError(json.loads(problem))
    return None if stream is None else _NativeSource(stream)


def example(temperature_c: float = 80.0, name: Optional[str] = None) -> Dict[str, Any]:
    """The run request of the embedded 16 t machine with ISO VG 46 oil at
    ``temperature_c`` [°C] (the paper's cases: 80 and 90), or the embedded example
    ``name`` (see :func:`examples`)."""
    if name is not None:
        text = _native.example_named(name)
        if text is None:
            raise KeyError(f"no example named {name!r}; known: {', '.join(examples())}")
        return json.loads(text)
    return json.loads(_native.example(float(temperature_c)))


def examples() -> List[str]:
    """The names of the embedded examples."""
    return list(_native.example_names())


def limits() -> Dict[str, Any]:
    """The limits enforced in process (the CLI's defaults)."""
    return json.loads(_native.limits())


def run(request: Request) -> Run:
    """Start a run; returns at once with its :class:`Run` (events ``run``, ``system``,
    ``modes``, ``static``, ``sample`` × N, ``summary``). Raises :class:`ProblemError`
    when the request is refused, before anything is computed."""
    return Run(_start("run", request))


def modes(request: Request) -> Run:
    """System, modes and static reactions only (``run``, ``system``, ``modes``,
    ``static``), no time integration."""
    return Run(_start("modes", request))


def validate(request: Request) -> None:
    """Return None when ``request`` would run, else raise :class:`ProblemError`."""
    _start("validate", request)


def sweep(request: Request, workers: Optional[int] = None) -> Sweep:
    """Start a sweep (``base``, ``vary``, optional ``shard``) on ``workers`` threads
    (default: every CPU): events ``sweep``, ``case`` × N as they finish, ``sweep_summary``."""
    return Sweep(_start("sweep", request, workers))


def measure(request: Request) -> Measurement:
    """Reconstruct θ from a measured run (``series`` or ``csv``, optional ``model`` or
    ``machine``, ``sensor``, ``simulate``): events ``measurement``, ``sample`` × N,
    ``summary``."""
    return Measurement(_start("measure", request))


def critical(request: Request) -> Critical:
    """The critical disturbance of a run request (optionally with ``coordinate`` and
    ``max_scale``): events ``critical``, ``probe`` × N, ``critical_summary``."""
    return Critical(_start("critical", request))
