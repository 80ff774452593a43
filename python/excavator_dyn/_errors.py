"""The exceptions of excavator_dyn, the same in process and through the client."""
from __future__ import annotations

from typing import Any, Dict, List, Optional


class ProblemError(ValueError):
    """A refused request: carries its RFC 9457 problem document.

    ``problem`` is the document (``type``, ``title``, ``status``, ``detail``, ``errors``),
    ``pointers`` the JSON pointers of every violation into the request, ``errors`` the
    violations themselves (``pointer``, ``detail``), ``status`` the HTTP status the service
    answers with (400 malformed, 422 invalid or over a limit; 413, 415, 503 … from the
    service only).
    """

    def __init__(self, problem: Dict[str, Any]) -> None:
        self.problem: Dict[str, Any] = dict(problem)
        self.status: Optional[int] = self.problem.get("status")
        self.errors: List[Dict[str, Any]] = list(self.problem.get("errors") or [])
        self.pointers: List[str] = [e.get("pointer", "") for e in self.errors]
        title = self.problem.get("title", "refused")
        detail = self.problem.get("detail", "")
        super().__init__(f"{title} ({self.status}): {detail}" if detail else title)


class RunError(RuntimeError):
    """A computation that started and did not finish: ``event`` is its ``error`` event
    (``kind``, ``detail``, ``t``), or None when it was cancelled."""

    def __init__(self, message: str, event: Optional[Dict[str, Any]]) -> None:
        super().__init__(message)
        self.event = event


class ServiceError(RuntimeError):
    """The service answered with an error that is not a problem document (``status``,
    ``body``), or could not be reached."""

    def __init__(self, message: str, status: Optional[int] = None, body: bytes = b"") -> None:
        super().__init__(message)
        self.status = status
        self.body = body
