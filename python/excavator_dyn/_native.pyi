"""Type stubs of the compiled module (python/src/lib.rs)."""
from typing import Dict, List, Optional, Tuple

__version__: str
SCHEMA_VERSION: str

class Stream:
    """One computation: its event log (growing while it computes), its end, its cancel flag."""

    def get(self, index: int, timeout_s: Optional[float] = None) -> Optional[str]:
        """Event ``index`` as a JSON line, waiting for it; None once the stream ended before it."""
    def wait(self, timeout_s: Optional[float] = None) -> bool:
        """Wait for the end (GIL released; Ctrl-C cancels and raises). True once ended."""
    def cancel(self) -> None:
        """Ask the computation to stop at its next sample, probe or case."""
    def status(self) -> Optional[Tuple[str, Optional[bool], Optional[str]]]:
        """``(status, verdict, detail)`` once ended, else None."""
    def find(self, name: str) -> List[str]:
        """The JSON lines of every logged event named ``name``."""
    def columns(self) -> Dict[str, Optional[bytes]]:
        """The samples as native-endian float64 bytes: ``t``, ``exact``, ``direct``,
        ``nonlinear``, ``far_track_n`` (runs), ``theta`` (measurements)."""
    def __len__(self) -> int: ...

def start(kind: str, body: bytes, workers: Optional[int] = None) -> Tuple[Optional[Stream], Optional[str]]:
    """Prepare ``body`` as a request of ``kind`` (run, modes, validate, sweep, measure,
    critical) and start it: ``(stream, None)``, ``(None, None)`` for a valid validate, or
    ``(None, problem_json)``."""

def example(temperature_c: float = 80.0) -> str: ...
def example_named(name: str) -> Optional[str]: ...
def example_names() -> List[str]: ...
def limits() -> str: ...
