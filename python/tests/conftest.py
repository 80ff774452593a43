"""Fixtures: the release CLI binary of the same crate, and the service started from it."""
import json
import os
import re
import subprocess
import threading
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _binary():
    path = os.environ.get("EXCAVATOR_DYN_BIN", os.path.join(ROOT, "target", "release", "excavator-dyn"))
    if not os.access(path, os.X_OK):
        message = (f"no release binary at {path}: run `cargo build --release` first "
                   "(or set EXCAVATOR_DYN_BIN)")
        if os.environ.get("EXCAVATOR_DYN_REQUIRE_TOOLS") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def binary():
    return _binary()


@pytest.fixture(scope="session")
def cli(binary, tmp_path_factory):
    """Run a CLI subcommand on a request; the parsed NDJSON events and the exit code."""
    tmp = tmp_path_factory.mktemp("cli")
    count = [0]

    def run(command, request, *args):
        count[0] += 1
        path = tmp / f"request-{count[0]}.json"
        path.write_text(request if isinstance(request, str) else json.dumps(request))
        proc = subprocess.run([binary, command, str(path), *args], capture_output=True, check=False)
        assert proc.returncode in (0, 3), proc.stderr.decode()
        return [json.loads(line) for line in proc.stdout.decode().splitlines()], proc.returncode

    return run


def start_server(binary, *args):
    """`excavator-dyn serve` on a free loopback port: (base URL, process)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("EXCAVATOR_DYN_") and k != "RUST_LOG"}
    proc = subprocess.Popen([binary, "serve", "--addr", "127.0.0.1:0", *args], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    found = {}
    ready = threading.Event()

    def read_log():
        for raw in proc.stderr:
            line = raw.decode("utf-8", "replace")
            m = re.search(r"listening on http://([0-9.]+:[0-9]+)", line)
            if m and not ready.is_set():
                found["addr"] = m.group(1)
                ready.set()
        ready.set()

    threading.Thread(target=read_log, daemon=True).start()
    if not ready.wait(30) or "addr" not in found:
        proc.kill()
        pytest.fail("the server did not log its address")
    return f"http://{found['addr']}", proc


def stop_server(proc):
    proc.terminate()
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture(scope="session")
def server(binary):
    """The release server on a free loopback port, its base URL; stopped at the end."""
    url, proc = start_server(binary)
    yield url
    stop_server(proc)


@pytest.fixture
def one_slot_server(binary):
    """A server with a single run slot."""
    url, proc = start_server(binary, "--max-concurrent-runs", "1")
    yield url
    stop_server(proc)


def chain(n, t_end, rtol=1e-8, interval=0.005):
    """A matrices request: a fixed-free chain of n masses with non-proportional damping and
    a velocity kick in the middle (the benchmark's chains, deterministic)."""
    m = [50.0 * (1 + 0.5 * ((7 * i) % 11) / 11) for i in range(n)]
    k = [2e5 * (1 + 0.5 * ((5 * i) % 13) / 13) for i in range(n)]
    c = [400.0 if i % 3 == 0 else 0.0 for i in range(n)]
    M = [[0.0] * n for _ in range(n)]
    K = [[0.0] * n for _ in range(n)]
    F = [[0.0] * n for _ in range(n)]
    for i in range(n):
        M[i][i] = m[i]
        K[i][i] += k[i]
        F[i][i] += c[i] + (200.0 if i % 20 == 7 else 0.0)
        if i + 1 < n:
            K[i][i] += k[i + 1]
            K[i][i + 1] = K[i + 1][i] = -k[i + 1]
            F[i][i] += c[i + 1]
            F[i + 1][i + 1] += c[i + 1]
            F[i][i + 1] = F[i + 1][i] = -c[i + 1]
    names = [f"x{i}" for i in range(n)]
    return {
        "model": {"kind": "matrices", "coordinates": names, "M": M, "F": F, "K": K},
        "initial": {"velocity": {names[n // 2]: 1.0}},
        "sampling": {"t_end_s": t_end, "interval_s": interval},
        "direct": {"method": "bdf", "rtol": rtol, "atol": 1e-10},
    }


@pytest.fixture
def make_chain():
    return chain


@pytest.fixture
def long_chain():
    """A run that lasts seconds on any machine, for the tests that act while it computes
    (each cancels it): 60 DOF over 3 000 s at rtol 1e-11, 20 001 samples. Its first
    samples stream within 0.04 s, and the whole run takes 6.8 s on the development
    machine. The 100 s run at rtol 1e-10 these tests used before takes only 0.26-0.45 s
    there, and a faster machine finished it inside a test's 0.3 s window."""
    return chain(60, 3000.0, rtol=1e-11, interval=0.15)


def wait_for(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()
