"""Result objects shared by the in-process functions and the HTTP client.

A result wraps a *source*: the growing log of one computation's events, read by index
(``get(i)`` waits for event ``i`` and returns it as a dict, or ``None`` once the stream
ended before it). The in-process source is the native stream; the client's is an NDJSON
response body. Everything else (arrays, summaries, ``to_pandas``) is built from the same
events, so both give the same objects.
"""
from __future__ import annotations

import json
import signal
import threading
from typing import Any, Dict, Iterator, List, Optional, Sequence

import numpy as np

from ._errors import RunError


class CoordinateArray(np.ndarray):
    """A 2-D array (samples × coordinates) whose columns carry the coordinates' names.

    ``a["theta3"]`` is the column of θ3 (a plain 1-D array), ``a.coordinates`` the names in
    column order; any other indexing gives plain NumPy arrays.
    """

    coordinates: tuple

    def __new__(cls, values: np.ndarray, coordinates: Sequence[str]) -> "CoordinateArray":
        obj = np.asarray(values).view(cls)
        obj.coordinates = tuple(coordinates)
        return obj

    def __array_finalize__(self, obj: Any) -> None:
        self.coordinates = getattr(obj, "coordinates", ())

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            try:
                j = self.coordinates.index(key)
            except ValueError:
                raise KeyError(f"no coordinate {key!r}; known: {', '.join(self.coordinates)}") from None
            return np.asarray(self)[:, j]
        return np.asarray(self)[key]

    def __reduce__(self):  # pickling keeps the names
        return (CoordinateArray, (np.asarray(self).copy(), self.coordinates))

    def to_dict(self) -> Dict[str, np.ndarray]:
        """The columns by coordinate name."""
        return {c: self[c] for c in self.coordinates}


def _cancel_on_sigint(source: Any):
    """While an iteration over events is open, Ctrl-C cancels its computation before the
    previous SIGINT handler runs (KeyboardInterrupt, by default), wherever the main thread
    is at the time: in the wait for the next event, or in the loop's body. Returns the
    function that puts the previous handler back. Only the main thread can set handlers;
    elsewhere (and under a handler that is not a function) nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):
        return lambda: None

    def handler(signum, frame):
        source.cancel()
        return previous(signum, frame)

    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main interpreter
        return lambda: None

    def restore() -> None:
        if signal.getsignal(signal.SIGINT) is handler:
            signal.signal(signal.SIGINT, previous)

    return restore


def _require_pandas():
    try:
        import pandas as pd
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("to_pandas() needs pandas: pip install pandas") from e
    return pd


class _Result:
    """What every result has: the events as they are computed, waiting, cancelling."""

    def __init__(self, source: Any) -> None:
        self._source = source

    @property
    def events(self) -> Iterator[Dict[str, Any]]:
        """Every event as a dict, in order, each as soon as it is computed (iterating again
        starts from the first). Ctrl-C during the iteration, in the loop's body too,
        cancels the computation."""
        return self._iter_events()

    def _iter_events(self) -> Iterator[Dict[str, Any]]:
        restore = _cancel_on_sigint(self._source)
        try:
            i = 0
            while True:
                ev = self._source.get(i)
                if ev is None:
                    return
                yield ev
                i += 1
        except KeyboardInterrupt:
            self._source.cancel()
            raise
        finally:
            restore()

    def wait(self, timeout: Optional[float] = None) -> bool:
        """Wait until the computation has ended (True), or ``timeout`` seconds (False)."""
        return self._source.wait(timeout)

    def cancel(self) -> None:
        """Stop the computation at its next sample (or probe, or case)."""
        self._source.cancel()

    @property
    def done(self) -> bool:
        """Whether the computation has ended."""
        return self._source.status() is not None

    @property
    def status(self) -> str:
        """``running``, ``completed``, ``failed`` or ``cancelled``."""
        s = self._source.status()
        return "running" if s is None else s[0]

    @property
    def error(self) -> Optional[Dict[str, Any]]:
        """The ``error`` event of a failed computation, else None."""
        self.wait()
        errors = self._source.find("error")
        return errors[0] if errors else None

    def _one(self, name: str) -> Optional[Dict[str, Any]]:
        found = self._source.find(name)
        return found[0] if found else None

    def _header(self, name: str) -> Dict[str, Any]:
        """A header event: waits only until it exists."""
        cache = self.__dict__.setdefault("_headers", {})
        if name in cache:
            return cache[name]
        i = 0
        while True:
            ev = self._source.get(i)
            if ev is None:
                break
            if ev.get("event") == name:
                cache[name] = ev
                return ev
            if ev.get("event") not in ("run", "system", "modes", "static", "sweep",
                                       "measurement", "critical"):
                break
            i += 1
        self._raise_if_failed(name)
        raise RunError(f"the stream has no {name!r} event", None)

    def _final(self, name: str) -> Dict[str, Any]:
        """A closing event: waits for the end; a failed or cancelled run raises RunError."""
        self.wait()
        ev = self._one(name)
        if ev is None:
            self._raise_if_failed(name)
            raise RunError(f"the stream has no {name!r} event", None)
        return ev

    def _raise_if_failed(self, wanted: str) -> None:
        self.wait()
        status = self._source.status()
        errors = self._source.find("error")
        if errors:
            raise RunError(errors[0].get("detail", "the computation failed"), errors[0])
        if status is not None and status[0] == "cancelled":
            raise RunError(f"the computation was cancelled before its {wanted!r} event", None)
        if status is not None and status[0] == "failed":
            raise RunError(status[2] or "the computation failed", None)

    @property
    def verdict(self) -> Optional[bool]:
        """Whether the request's criteria passed (None: no criteria, or not completed)."""
        self.wait()
        s = self._source.status()
        return None if s is None else s[1]

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.status}, {len(self._source)} events>"


class Run(_Result):
    """A run (``run``) or its header only (``modes``).

    Attributes wait for what they need: ``coordinates``, ``system``, ``modes`` and
    ``static`` only for the header events; ``t``, ``exact``, ``direct``, ``nonlinear``,
    ``far_track_n`` and ``summary`` for the end of the run.
    """

    @property
    def run_event(self) -> Dict[str, Any]:
        """The ``run`` event: version, request hash, the settings as resolved."""
        return self._header("run")

    @property
    def coordinates(self) -> List[str]:
        """The generalized coordinates' names, in column order."""
        return list(self.run_event["coordinates"])

    @property
    def system(self) -> Dict[str, Any]:
        """The ``system`` event: M, F, K, units, derived quantities."""
        return self._header("system")

    @property
    def modes(self) -> Dict[str, Any]:
        """The ``modes`` event: normal and complex modes, condition number, stability."""
        return self._header("modes")

    @property
    def static(self) -> Dict[str, Any]:
        """The ``static`` event: track reactions, stability ratio, chamber pressures."""
        return self._header("static")

    @property
    def summary(self) -> Dict[str, Any]:
        """The ``summary`` event (raises RunError when the run failed or was cancelled)."""
        return self._final("summary")

    def _columns(self) -> Dict[str, Any]:
        cached = getattr(self, "_cols", None)
        if cached is not None:
            return cached
        self.wait()
        self._raise_if_failed("summary")
        n = len(self.coordinates)
        raw = self._source.columns()
        cols: Dict[str, Any] = {"t": np.frombuffer(raw["t"], dtype=np.float64)}
        for key in ("exact", "direct", "nonlinear"):
            b = raw.get(key)
            cols[key] = None if b is None else CoordinateArray(
                np.frombuffer(b, dtype=np.float64).reshape(-1, n), self.coordinates)
        far = raw.get("far_track_n")
        cols["far_track_n"] = None if far is None else np.frombuffer(far, dtype=np.float64)
        self._cols = cols
        return cols

    @property
    def t(self) -> np.ndarray:
        """Sample times [s], shape (N,)."""
        return self._columns()["t"]

    @property
    def exact(self) -> CoordinateArray:
        """The exact modal solution q(t), shape (N, n), SI units (m, rad)."""
        return self._columns()["exact"]

    @property
    def direct(self) -> Optional[CoordinateArray]:
        """The direct implicit solution q(t), (N, n); None with method ``none``."""
        return self._columns()["direct"]

    @property
    def nonlinear(self) -> Optional[CoordinateArray]:
        """The nonlinear model's q(t), (N, n), when the request asked for it (NaN after its
        integration ended early); else None."""
        return self._columns()["nonlinear"]

    @property
    def far_track_n(self) -> Optional[np.ndarray]:
        """Far-track reaction from the exact solution [N], (N,); None for a matrices model."""
        return self._columns()["far_track_n"]

    def to_pandas(self):
        """The samples as a DataFrame indexed by ``t_s``, with columns
        ``(solution, coordinate)``: ``("exact", "theta3")``, ``("direct", ...)``,
        ``("nonlinear", ...)``, and ``far_track_n``."""
        pd = _require_pandas()
        parts, keys = [], []
        for key in ("exact", "direct", "nonlinear"):
            a = self._columns()[key]
            if a is not None:
                parts.append(pd.DataFrame(np.asarray(a), columns=list(a.coordinates)))
                keys.append(key)
        df = pd.concat(parts, axis=1, keys=keys, names=["solution", "coordinate"])
        far = self.far_track_n
        if far is not None:
            df[("far_track_n", "")] = far
        df.index = pd.Index(self.t, name="t_s")
        return df


class Sweep(_Result):
    """A sweep: ``header``, ``cases`` (in index order), ``summary``."""

    @property
    def header(self) -> Dict[str, Any]:
        """The ``sweep`` event: cases, shard, pointers."""
        return self._header("sweep")

    @property
    def cases(self) -> List[Dict[str, Any]]:
        """Every finished case (``index``, ``values``, ``modes``, ``summary``) by index."""
        self.wait()
        return sorted(self._source.find("case"), key=lambda c: c["index"])

    @property
    def failed_cases(self) -> List[Dict[str, Any]]:
        """The ``error`` events of cases that failed part-way."""
        self.wait()
        return self._source.find("error")

    @property
    def summary(self) -> Dict[str, Any]:
        """The ``sweep_summary`` event."""
        return self._final("sweep_summary")

    def to_pandas(self):
        """One row per case: the values it set (a column per pointer), then per coordinate
        ``peak``, ``period_s`` and ``damping_time_s``, and the stability margin."""
        pd = _require_pandas()
        rows = []
        for case in self.cases:
            row: Dict[str, Any] = {"index": case["index"]}
            row.update(case["values"])
            s = case["summary"]
            for name, c in s.get("coordinates", {}).items():
                for k in ("peak", "period_s", "damping_time_s"):
                    row[f"{name}.{k}"] = c.get(k)
            stab = s.get("stability") or {}
            for k in ("margin", "far_track_min_n", "lift_off"):
                if k in stab:
                    row[f"stability.{k}"] = stab[k]
            rows.append(row)
        return pd.DataFrame(rows).set_index("index")


class Measurement(_Result):
    """A measured run: ``header``, ``t``, ``theta`` (reconstructed coordinates), ``summary``."""

    @property
    def header(self) -> Dict[str, Any]:
        """The ``measurement`` event: channels, coordinates, sensor geometry."""
        return self._header("measurement")

    @property
    def coordinates(self) -> List[str]:
        return list(self.header["coordinates"])

    def _columns(self) -> Dict[str, Any]:
        cached = getattr(self, "_cols", None)
        if cached is not None:
            return cached
        self.wait()
        self._raise_if_failed("summary")
        raw = self._source.columns()
        names = self.coordinates
        self._cols = {
            "t": np.frombuffer(raw["t"], dtype=np.float64),
            "theta": CoordinateArray(
                np.frombuffer(raw["theta"], dtype=np.float64).reshape(-1, len(names)), names),
        }
        return self._cols

    @property
    def t(self) -> np.ndarray:
        """Sample times [s]."""
        return self._columns()["t"]

    @property
    def theta(self) -> CoordinateArray:
        """The reconstructed coordinates, (N, k), m and rad."""
        return self._columns()["theta"]

    @property
    def summary(self) -> Dict[str, Any]:
        """The ``summary`` event: per coordinate indicators, the comparison if simulated."""
        return self._final("summary")

    def to_pandas(self):
        """The reconstructed coordinates as a DataFrame indexed by ``t_s``."""
        pd = _require_pandas()
        th = self.theta
        return pd.DataFrame(np.asarray(th), columns=list(th.coordinates),
                            index=pd.Index(self.t, name="t_s"))


class Critical(_Result):
    """A critical study: ``header``, ``probes``, ``summary``."""

    @property
    def header(self) -> Dict[str, Any]:
        """The ``critical`` event: coordinate, base rate, settings."""
        return self._header("critical")

    @property
    def probes(self) -> List[Dict[str, Any]]:
        """Every nonlinear probe (scale, rate, lifted, tipped), in order."""
        self.wait()
        return self._source.find("probe")

    @property
    def summary(self) -> Dict[str, Any]:
        """The ``critical_summary`` event: lift-off and tipping scales and rates."""
        return self._final("critical_summary")

    def to_pandas(self):
        """The probes as a DataFrame."""
        pd = _require_pandas()
        return pd.DataFrame(self.probes)


def _columns_from_events(events: List[Dict[str, Any]]) -> Dict[str, Optional[bytes]]:
    """The native stream's ``columns()`` for a log of event dicts (the HTTP client)."""
    t, exact, direct, nonlinear, far, theta = [], [], [], [], [], []
    names: List[str] = []
    n = 0
    has_nonlinear = False
    for ev in events:
        kind = ev.get("event")
        if kind == "run":
            n = len(ev["coordinates"])
            has_nonlinear = ev.get("nonlinear") is not None
        elif kind == "measurement":
            names = ev["coordinates"]
        elif kind == "sample" and "exact" in ev:
            t.append(ev["t"])
            exact.append(ev["exact"])
            if "direct" in ev:
                direct.append(ev["direct"])
            if has_nonlinear:
                nl = ev.get("nonlinear")
                nonlinear.append(nl["q"] if nl else [float("nan")] * n)
            if "far_track_n" in ev:
                far.append(ev["far_track_n"])
        elif kind == "sample":
            t.append(ev["t"])
            theta.append([ev["theta"].get(c, float("nan")) for c in names])

    def pack(rows, present=True):
        if not present:
            return None
        return np.asarray(rows, dtype=np.float64).tobytes()

    return {
        "t": pack(t),
        "exact": pack(exact),
        "direct": pack(direct, bool(direct)),
        "nonlinear": pack(nonlinear, has_nonlinear),
        "far_track_n": pack(far, bool(far)),
        "theta": pack(theta),
    }


def _loads(line: Optional[str]) -> Optional[Dict[str, Any]]:
    return None if line is None else json.loads(line)
