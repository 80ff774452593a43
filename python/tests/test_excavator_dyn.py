"""excavator_dyn in process against the CLI (bit for bit), through the Client against the
release server, refusals, cancellation and threads."""
import json
import os
import signal
import threading
import time

import numpy as np
import pytest

import excavator_dyn as ed
from conftest import ROOT, wait_for

VOLATILE = {"timings", "wall_time_s", "rhs_s", "jacobian_s", "integrator_s"}


def stable(value):
    """A summary without its clocks (the only fields that differ between two runs)."""
    if isinstance(value, dict):
        return {k: stable(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [stable(v) for v in value]
    return value


def bits(a):
    """The exact bit patterns (so that -0.0 ≠ 0.0 and NaN = NaN of the same payload)."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.uint64)


def samples_of(events):
    return [e for e in events if e["event"] == "sample"]


def assert_same_run(result, events):
    """A Run holds exactly the samples and header/summary events of an NDJSON stream."""
    samples = samples_of(events)
    assert len(samples) == len(result.t) > 0
    np.testing.assert_array_equal(bits(result.t), bits([s["t"] for s in samples]))
    np.testing.assert_array_equal(bits(result.exact), bits([s["exact"] for s in samples]))
    if "direct" in samples[0]:
        np.testing.assert_array_equal(bits(result.direct), bits([s["direct"] for s in samples]))
    else:
        assert result.direct is None
    if any("nonlinear" in s for s in samples):
        n = len(result.coordinates)
        want = [s["nonlinear"]["q"] if "nonlinear" in s else [np.nan] * n for s in samples]
        np.testing.assert_array_equal(bits(result.nonlinear), bits(want))
    if "far_track_n" in samples[0]:
        np.testing.assert_array_equal(bits(result.far_track_n), bits([s["far_track_n"] for s in samples]))
    by_name = {e["event"]: e for e in events if e["event"] != "sample"}
    for name in ("run", "system", "modes", "static"):
        assert getattr(result, {"run": "run_event"}.get(name, name)) == by_name[name]
    assert stable(result.summary) == stable(by_name["summary"])
    # The events iterator gives the same stream, clocks aside.
    assert stable(list(result.events)) == stable(events)


def nonlinear_request():
    req = ed.example(80)
    req["nonlinear"] = {}
    req["sampling"] = {"t_end_s": 2.0, "interval_s": 0.005}
    return req


# -- in process against the CLI -------------------------------------------------------------

@pytest.mark.parametrize("case", ["default-80", "default-90", "nonlinear", "none", "chain"])
def test_run_in_process_is_the_cli_bit_for_bit(cli, case, make_chain):
    req = {
        "default-80": lambda: ed.example(80),
        "default-90": lambda: ed.example(temperature_c=90),
        "nonlinear": nonlinear_request,
        "none": lambda: dict(ed.example(80), direct={"method": "none"}),
        "chain": lambda: make_chain(12, 1.0),
    }[case]()
    events, _ = cli("run", req)
    r = ed.run(req)
    assert_same_run(r, events)
    assert r.status == "completed"


def test_modes_in_process_is_the_cli(cli):
    req = ed.example(90)
    events, _ = cli("modes", req)
    r = ed.modes(req)
    assert list(r.events) == events
    assert r.modes == events[2] and r.modes["event"] == "modes"
    assert r.modes["complex"] and r.status == "completed"


def test_example_is_the_cli(binary):
    import subprocess
    for t in (80, 90, 65.5):
        out = subprocess.run([binary, "example", "--temperature-c", str(t)], capture_output=True, check=True)
        assert ed.example(temperature_c=t) == json.loads(out.stdout)
    assert ed.examples() == ["excavator-16t-80c", "excavator-16t-90c"]
    assert ed.example(name="excavator-16t-90c") == ed.example(90)


def test_sweep_in_process_is_the_cli(cli):
    with open(os.path.join(ROOT, "api", "examples", "sweep-oil-temperature.json")) as f:
        req = json.load(f)
    events, _ = cli("sweep", req, "--ordered")
    s = ed.sweep(req, workers=2)
    cli_cases = [e for e in events if e["event"] == "case"]
    assert len(s.cases) == len(cli_cases) == s.header["cases"] > 1
    assert [stable(c) for c in s.cases] == [stable(c) for c in cli_cases]
    assert stable(s.summary) == stable(events[-1])
    df = s.to_pandas()
    assert list(df.index) == [c["index"] for c in cli_cases]
    assert "/model/oil/temperature_c" in df.columns


def test_measure_in_process_is_the_cli(cli):
    with open(os.path.join(ROOT, "api", "examples", "measured-run-synthetic.csv")) as f:
        text = f.read()
    events, _ = cli("measure", text, "--sensor-a1", "0.5", "--footprint-length", "3.16", "--simulate")
    m = ed.measure({"csv": text, "sensor": {"a1_m": 0.5, "footprint_length_m": 3.16}, "simulate": True})
    samples = samples_of(events)
    assert m.header == events[0]
    np.testing.assert_array_equal(bits(m.t), bits([s["t"] for s in samples]))
    want = [[s["theta"].get(c, np.nan) for c in m.coordinates] for s in samples]
    np.testing.assert_array_equal(bits(m.theta), bits(want))
    assert stable(m.summary) == stable(events[-1])
    assert m.to_pandas().shape == (len(samples), len(m.coordinates))


def test_critical_in_process_is_the_cli(cli):
    req = ed.example(80)
    req["max_scale"] = 2.0
    events, _ = cli("critical", req)
    c = ed.critical(req)
    assert c.probes == [e for e in events if e["event"] == "probe"]
    assert stable(c.summary) == stable(events[-1])
    assert c.header == events[0]
    assert c.summary["lift_off_scale"] is not None


def test_coordinate_names_and_pandas():
    r = ed.run(ed.example(80))
    assert r.exact.coordinates == tuple(r.coordinates) == ("theta0", "theta1", "theta2", "theta3", "theta4", "theta5")
    np.testing.assert_array_equal(r.exact["theta3"], np.asarray(r.exact)[:, 3])
    with pytest.raises(KeyError, match="theta9"):
        r.exact["theta9"]
    assert r.exact.to_dict()["theta5"] is not None
    df = r.to_pandas()
    assert df.index.name == "t_s" and len(df) == len(r.t)
    np.testing.assert_array_equal(df[("direct", "theta4")].to_numpy(), r.direct["theta4"])
    np.testing.assert_array_equal(df["far_track_n"].to_numpy().ravel(), r.far_track_n)


def test_events_stream_while_computing(long_chain):
    r = ed.run(long_chain)
    first = None
    for ev in r.events:
        if ev["event"] == "sample":
            first = ev
            break
    # The first sample arrived while the run was still going.
    assert first is not None and first["t"] == 0.0
    assert not r.done
    r.cancel()
    assert wait_for(lambda: r.done, 5.0)
    assert r.status == "cancelled"
    with pytest.raises(ed.RunError):
        r.summary


# -- refusals -------------------------------------------------------------------------------

def bad_request():
    req = ed.example(80)
    req["sampling"] = {"t_end_s": -1.0, "interval_s": 0.005}
    return req


def test_422_raises_the_problem_with_its_pointer():
    for call in (ed.validate, ed.run, ed.modes, ed.critical):
        with pytest.raises(ed.ProblemError) as info:
            call(bad_request())
        e = info.value
        assert e.status == 422
        assert e.pointers == ["/sampling/t_end_s"]
        assert e.problem["type"].endswith("/invalid")
        assert e.problem["errors"][0]["pointer"] == "/sampling/t_end_s"
    with pytest.raises(ed.ProblemError) as info:
        ed.run('{"model": ')
    assert info.value.status == 400 and info.value.problem["line"] == 1
    with pytest.raises(ed.ProblemError) as info:
        ed.sweep({"base": ed.example(80), "vary": {"/model/oil/nope": [1, 2]}})
    assert info.value.status == 422 and info.value.pointers == ["/base/model/oil/nope"]
    assert ed.validate(ed.example(80)) is None


# -- cancellation ---------------------------------------------------------------------------

def test_ctrl_c_cancels_a_run_within_half_a_second(long_chain):
    r = ed.run(long_chain)
    assert wait_for(lambda: len(r._source) > 10, 30.0)
    sent = {}

    def interrupt():
        sent["at"] = time.monotonic()
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(0.2, interrupt)
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        r.wait()
    assert wait_for(lambda: r.done, 0.5 - (time.monotonic() - sent["at"]))
    stopped = time.monotonic() - sent["at"]
    assert r.status == "cancelled", r.status
    assert stopped < 0.5, stopped
    samples = sum(1 for e in r.events if e["event"] == "sample")
    assert 0 < samples < 20001


def test_ctrl_c_while_iterating_events_cancels(long_chain):
    r = ed.run(long_chain)
    seen = 0
    with pytest.raises(KeyboardInterrupt):
        for e in r.events:
            seen += 1
            # Ctrl-C at the first sample, while the run goes on (a timer of 0.3 s raced
            # a run that a fast machine finished before it).
            if e["event"] == "sample":
                os.kill(os.getpid(), signal.SIGINT)
    t0 = time.monotonic()
    assert wait_for(lambda: r.done, 0.5)
    assert time.monotonic() - t0 < 0.5 and r.status == "cancelled" and seen > 0


# -- threads --------------------------------------------------------------------------------

def test_two_runs_compute_at_the_same_time(long_chain):
    """Two runs of one process progress together: each has streamed samples while the other
    is still running (a lock around the pipeline, or a run that held the GIL, would keep the
    second at none until the first ended). No wall time is compared: on a machine that
    packs threads onto one CPU, a speed-up says nothing about the code."""
    runs = [ed.run(long_chain) for _ in range(2)]
    try:
        assert wait_for(lambda: all(len(r._source) > 10 for r in runs), 30.0)
        assert not any(r.done for r in runs)
    finally:
        for r in runs:
            r.cancel()
    for r in runs:
        r.wait()
        assert r.status == "cancelled"


# -- the client against the release server --------------------------------------------------

def test_client_gives_the_in_process_samples(server):
    c = ed.Client(server)
    assert c.examples() == ed.examples()
    assert c.example(80) == ed.example(80) and c.example(90) == ed.example(90)
    for req in (c.example(80), c.example(temperature_c=90), nonlinear_request()):
        remote, local = c.run(req), ed.run(req)
        # NDJSON carries shortest round-trip decimals: the same doubles come back.
        np.testing.assert_array_equal(bits(remote.t), bits(local.t))
        np.testing.assert_array_equal(bits(remote.exact), bits(local.exact))
        np.testing.assert_array_equal(bits(remote.direct), bits(local.direct))
        if local.nonlinear is not None:
            np.testing.assert_array_equal(bits(remote.nonlinear), bits(local.nonlinear))
        np.testing.assert_array_equal(bits(remote.far_track_n), bits(local.far_track_n))
        assert remote.coordinates == local.coordinates
        assert remote.modes == local.modes
        assert stable(remote.summary) == stable(local.summary)
        assert remote.status == "completed"
    assert c.example(65.0) == ed.example(65.0)
    m = c.modes(ed.example(80))
    assert m.modes == ed.modes(ed.example(80)).modes
    m.wait()
    assert m.status == "completed"


def test_client_studies_match_in_process(server):
    c = ed.Client(server)
    with open(os.path.join(ROOT, "api", "examples", "sweep-oil-temperature.json")) as f:
        req = json.load(f)
    remote, local = c.sweep(req), ed.sweep(req)
    assert [stable(x) for x in remote.cases] == [stable(x) for x in local.cases]
    with open(os.path.join(ROOT, "api", "examples", "measured-run-synthetic.csv")) as f:
        m = {"csv": f.read(), "sensor": {"a1_m": 0.5, "footprint_length_m": 3.16}}
    remote, local = c.measure(m), ed.measure(m)
    np.testing.assert_array_equal(bits(remote.theta), bits(local.theta))
    assert stable(remote.summary) == stable(local.summary)


def test_client_422_raises_the_same_exception(server):
    c = ed.Client(server)
    for call in (c.validate, c.run, c.modes):
        with pytest.raises(ed.ProblemError) as info:
            call(bad_request())
        assert info.value.status == 422
        assert info.value.pointers == ["/sampling/t_end_s"]
    assert c.validate(ed.example(80)) is None
    with pytest.raises(ed.ProblemError) as info:
        c.example(name="no-such-machine")
    assert info.value.status == 404


def test_client_streams_and_cancels(server, long_chain):
    c = ed.Client(server)
    r = c.run(long_chain)
    first = next(e for e in r.events if e["event"] == "sample")
    assert first["t"] == 0.0 and not r.done
    r.cancel()
    assert r.status == "cancelled"
    # The service noticed: a new run gets a permit again at once.
    assert c.run(ed.example(80)).summary["samples"] == 2001


def test_the_gil_is_free_while_a_thread_waits_for_its_run(long_chain):
    """While one thread waits for a long run (and the run computes), another runs Python
    code: a wait that held the GIL would leave it no bytecode at all."""
    r = ed.run(long_chain)
    waiting = threading.Thread(target=r.wait)
    waiting.start()
    assert wait_for(lambda: len(r._source) > 10, 30.0)
    ticks, end = 0, time.monotonic() + 0.3
    while time.monotonic() < end:
        ticks += 1
    assert not r.done and waiting.is_alive()
    r.cancel()
    waiting.join(5.0)
    assert not waiting.is_alive() and r.status == "cancelled"
    assert ticks > 1000, ticks


def test_client_at_capacity_retries_then_raises_503(one_slot_server, long_chain):
    busy = ed.Client(one_slot_server).run(long_chain)
    assert next(e for e in busy.events if e["event"] == "sample")
    with pytest.raises(ed.ProblemError) as info:
        ed.Client(one_slot_server, retries=0).run(ed.example(80))
    assert info.value.status == 503
    t0 = time.monotonic()
    with pytest.raises(ed.ProblemError) as info:
        ed.Client(one_slot_server, retries=2, max_retry_wait=0.1).run(ed.example(80))
    assert info.value.status == 503 and time.monotonic() - t0 >= 0.2
    # The slot frees once the busy run is cancelled: a client that retries gets in.
    busy.cancel()
    r = ed.Client(one_slot_server, retries=5, max_retry_wait=0.2).run(ed.example(80))
    assert r.summary["samples"] == 2001


def test_dropping_a_result_cancels_its_run(long_chain):
    """Nobody can read the events any more: the computation stops (this process's CPU
    time stands still afterwards, while it grew during the run)."""
    import gc
    r = ed.run(long_chain)
    assert wait_for(lambda: len(r._source) > 10, 30.0)
    c0 = time.process_time()
    time.sleep(0.3)
    running = time.process_time() - c0
    del r
    gc.collect()
    time.sleep(0.1)  # the run notices at its next sample
    c0 = time.process_time()
    time.sleep(0.3)
    after = time.process_time() - c0
    assert running > 0.01 and after < 0.2 * running, (running, after)
