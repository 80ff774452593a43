#!/usr/bin/env python3
"""Write the seed corpus of every fuzz target and the dictionary, from the project's own files.

    python3 fuzz/seeds.py [path/to/excavator-dyn]

Sources: tests/hostile/corpus.json (every hostile body), api/examples/*.json, the output of
`excavator-dyn example` and `example --temperature-c 90` (when a binary is given or found
at target/release/excavator-dyn), the requests quoted in tests/fuzz_requests.rs, and a few
hand-written sweeps and measurements in this file. Each seed is written pretty and compact
under fuzz/corpus/<target>/seed-<name>; files already there (the minimized corpus of earlier
runs) are kept. The dictionary fuzz/request.dict lists every property name and string enum
value of api/request.schema.json and of the sweep and measurement schemas in
api/openapi.json, the measurement channels and the embedded machines' names.
"""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FUZZ = os.path.join(ROOT, "fuzz")


def load(rel):
    with open(os.path.join(ROOT, rel), encoding="utf-8") as f:
        return json.load(f)


def write(target, name, body):
    d = os.path.join(FUZZ, "corpus", target)
    os.makedirs(d, exist_ok=True)
    data = body if isinstance(body, bytes) else body.encode("utf-8")
    with open(os.path.join(d, "seed-" + name), "wb") as f:
        f.write(data)


def write_json(target, name, doc, raw=None):
    """The document as the project has it (or pretty), and compact."""
    write(target, name, raw if raw is not None else json.dumps(doc, indent=2))
    write(target, name + "-compact", json.dumps(doc, separators=(",", ":")))


def compact(doc):
    return json.dumps(doc, separators=(",", ":"))


def raw(rel):
    with open(os.path.join(ROOT, rel), "rb") as f:
        return f.read()


def example_outputs():
    exe = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "target/release/excavator-dyn")
    out = {}
    if not os.access(exe, os.X_OK):
        print(f"seeds: no binary at {exe}: skipping the `example` outputs", file=sys.stderr)
        return out
    for name, args in [("example-80c", []), ("example-90c", ["--temperature-c", "90"])]:
        text = subprocess.run([exe, "example", *args], check=True, capture_output=True).stdout
        out[name] = (json.loads(text), text)
    return out


MATRICES = {
    "model": {
        "kind": "matrices",
        "coordinates": ["x1", "x2"],
        "M": [[1, 0], [0, 2]],
        "F": [[0.4, -0.1], [-0.1, 0.3]],
        "K": [[40, -10], [-10, 20]],
    },
    "initial": {"displacement": {"x1": 0.01}, "velocity": {"x2": -0.5}},
    "sampling": {"t_end_s": 0.5, "interval_s": 0.01},
}


def run_seeds(examples):
    for case in load("tests/hostile/corpus.json"):
        write("run_request", "hostile-" + case["name"], case["body"])
    base = load("api/examples/excavator-16t.json")
    write_json("run_request", "excavator-16t", base, raw("api/examples/excavator-16t.json"))
    for name, (doc, text) in examples.items():
        write_json("run_request", name, doc, text)
    write_json("run_request", "matrices", MATRICES)
    full = json.loads(json.dumps(MATRICES))
    full.update(
        {
            "schema_version": "1.0",
            "direct": {"method": "generalized-alpha", "rho_inf": 0.8, "step_s": 0.005},
            "damping_threshold": 0.02,
            "criteria": {
                "min_stability_margin": 0.1,
                "min_static_stability_ratio": 1.2,
                "max_damping_time_s": 5,
                "max_crosscheck_rel_diff": 0.01,
                "min_damping_ratio": 0.01,
                "require_stable": True,
            },
        }
    )
    write("run_request", "matrices-all-settings", compact(full))
    for method in ["bdf", "esdirk34", "tr-bdf2", "none"]:
        doc = json.loads(json.dumps(base))
        doc["direct"] = {"method": method, "rtol": 1e-6, "atol": 1e-9}
        doc["sampling"] = {"t_end_s": 2, "interval_s": 0.01}
        write("run_request", "excavator-direct-" + method, json.dumps(doc, separators=(",", ":")))


def sweep_seeds(examples):
    for f in ["sweep-oil-temperature.json", "sweep-paper-80-90c.json"]:
        write_json("sweep_request", f[: -len(".json")], load("api/examples/" + f), raw("api/examples/" + f))
    base = load("api/examples/excavator-16t.json")
    for name, (doc, _) in examples.items():
        sweep = {"base": doc, "vary": {"/model/pose_deg/theta3": [-10, 0, 10]}, "shard": {"index": 1, "count": 2}}
        write("sweep_request", "pose-" + name, compact(sweep))
    small = {
        "base": MATRICES,
        "vary": {
            "/model/K/0/0": {"from": 20, "to": 60, "steps": 3},
            "/initial/displacement/x1": [0.01, 0.02],
            "/sampling/interval_s": [0.01],
        },
    }
    write_json("sweep_request", "matrices", small)
    write("sweep_request", "matrices-shard", compact(dict(small, shard={"index": 2, "count": 3})))
    refusals = {
        "too-many-cases": {"base": MATRICES, "vary": {"/model/K/0/0": {"from": 1, "to": 2, "steps": 100000}}},
        "overflowing-count": {
            "base": MATRICES,
            "vary": {"/a": {"from": 1, "to": 2, "steps": 18446744073709551615}, "/b": {"from": 1, "to": 2, "steps": 2}},
        },
        "bad-shard": {"base": MATRICES, "vary": {"/damping_threshold": [0.1]}, "shard": {"index": 3, "count": 3}},
        "zero-steps": {"base": MATRICES, "vary": {"/damping_threshold": {"from": 0.1, "to": 0.2, "steps": 0}}},
        "empty-list": {"base": MATRICES, "vary": {"/damping_threshold": []}},
        "no-slash": {"base": MATRICES, "vary": {"damping_threshold": [0.1]}},
        "missing-parent": {"base": MATRICES, "vary": {"/nowhere/x": [1]}},
        "index-past-end": {"base": MATRICES, "vary": {"/model/M/5": [[1, 0]]}},
        "escaped-pointer": {"base": MATRICES, "vary": {"/initial/displacement/a~1b~0c": [1]}},
        "bad-case-value": {"base": MATRICES, "vary": {"/sampling/t_end_s": [1, -1]}},
        "bad-base": {"base": {"model": {"kind": "matrices"}}, "vary": {}},
        "base-not-object": {"base": [1, 2], "vary": {"/0": [3]}},
        "unknown-field": {"base": MATRICES, "vary": {}, "extra": 1},
        "vary-with-model": {"base": {"model": base["model"]}, "vary": {"/model": [MATRICES["model"], base["model"]]}},
    }
    for name, doc in refusals.items():
        write("sweep_request", name, json.dumps(doc, separators=(",", ":")))


def measurement_seeds():
    base = load("api/examples/excavator-16t.json")
    cyl = base["model"]["cylinders"]
    n = 12
    t = [round(0.01 * i, 4) for i in range(n)]
    cols = {"t": t}
    cols["c1"] = [0.002 + 0.001 * ((-1) ** i) / (i + 1) for i in range(n)]
    cols["c2"] = [0.0005 * ((-1) ** i) for i in range(n)]
    for ch, c in [("c3", cyl["boom"]), ("c4", cyl["stick"]), ("c5", cyl["bucket"])]:
        mid = 0.5 * (c["c_min_m"] + c["c_max_m"])
        cols[ch] = [round(mid + 0.001 * ((-1) ** i), 6) for i in range(n)]
    for k, ch in enumerate(["p21", "p22", "p31", "p32", "p41", "p42", "p51", "p52"]):
        cols[ch] = [round(5 + k + 0.1 * ((-1) ** i), 3) for i in range(n)]
    names = list(cols)
    csv = ",".join(names) + "\n" + "".join(",".join(repr(cols[c][i]) for c in names) + "\n" for i in range(n))
    short = "t,c1,c3\n0,0.001,2.65\n0.01,0.0005,2.66\n0.02,-0.0004,2.655\n"
    # Bodies of POST /v1/measurements.
    write_json("measurement", "series-all-channels", {"series": cols})
    write("measurement", "csv-all-channels", compact({"csv": csv}))
    write("measurement", "csv-short", json.dumps({"csv": short}))
    write(
        "measurement",
        "machine-sensor",
        compact({"machine": "excavator-16t-90c", "sensor": {"a1_m": 0.3, "footprint_length_m": 3.0}, "csv": short}),
    )
    write("measurement", "model", compact({"model": base["model"], "series": {"t": t, "c1": cols["c1"], "c3": cols["c3"]}}))
    write("measurement", "simulate", json.dumps({"simulate": True, "csv": short}))
    refusals = {
        "no-t": {"series": {"c1": [0, 1]}},
        "t-not-increasing": {"series": {"t": [0, 0.1, 0.1], "c1": [0, 1, 2]}},
        "unknown-channel": {"series": {"t": [0, 0.1], "c9": [0, 1]}},
        "ragged": {"series": {"t": [0, 0.1], "c1": [0]}},
        "csv-not-a-number": {"csv": "t,c1\n0,0\n0.1,abc\n"},
        "csv-nan": {"csv": "t,c1\n0,0\n0.1,NaN\n"},
        "unknown-machine": {"machine": "crane", "csv": "t,c1\n0,0\n0.1,0\n"},
        "both": {"csv": short, "series": {"t": [0, 1]}},
        "neither": {"sensor": {"a1_m": 1}},
        "model-and-machine": {"model": base["model"], "machine": "excavator-16t-80c", "csv": short},
        "matrices-model": {"model": MATRICES["model"], "csv": short},
        "singular-sensor": {"sensor": {"a1_m": 1.5, "footprint_length_m": 3.0}, "csv": short},
        "outside-stroke": {"csv": "t,c3\n0,2.0\n0.1,9.0\n"},
    }
    for name, doc in refusals.items():
        write("measurement", name, json.dumps(doc, separators=(",", ":")))
    # Files of `excavator-dyn measure`: CSV text and a JSON series object.
    write("measurement", "file-csv", csv)
    write("measurement", "file-csv-short", short)
    write("measurement", "file-csv-quoted-header", '"t","c1"\r\n0,0\r\n0.1,1e-3\r\n\r\n')
    write("measurement", "file-json", json.dumps(cols, separators=(",", ":")))
    write("measurement", "file-empty", "")


def dictionary():
    words = set()

    def walk(o):
        if isinstance(o, dict):
            for k, v in o.items():
                if k == "properties" and isinstance(v, dict):
                    words.update(v.keys())
                if k == "enum" and isinstance(v, list):
                    words.update(x for x in v if isinstance(x, str))
                if k == "const" and isinstance(v, str):
                    words.add(v)
                walk(v)
        elif isinstance(o, list):
            for x in o:
                walk(x)

    walk(load("api/request.schema.json"))
    schemas = load("api/openapi.json")["components"]["schemas"]
    for name in ["SweepRequest", "Values", "Range", "Shard", "MeasurementRequest", "SensorGeometry"]:
        walk(schemas[name])
    words.update(["c1", "c2", "c3", "c4", "c5", "p21", "p22", "p31", "p32", "p41", "p42", "p51", "p52", "t"])
    words.update(["excavator-16t-80c", "excavator-16t-90c", "1.0"])
    words.update(["theta0", "theta1", "theta2"])
    lines = ["# JSON keys and string values of the run, sweep and measurement requests.",
             "# Written by fuzz/seeds.py from api/request.schema.json and api/openapi.json."]
    for w in sorted(words):
        lines.append('"%s"' % w.replace("\\", "\\\\").replace('"', '\\"'))
        lines.append('"\\"%s\\":"' % w.replace("\\", "\\\\").replace('"', '\\"'))
    lines += ["# JSON and CSV punctuation and numbers at the edges."]
    for tok in ['{"', '":', '":{', '":[', '},"', '],"', "null", "true", "false",
                "1e308", "-1e308", "1e-320", "1e400", "-0", "18446744073709551615",
                "18446744073709551616", "NaN", "inf", "\\u0000", "\\ud800", "~0", "~1"]:
        lines.append('"%s"' % tok.replace("\\", "\\\\").replace('"', '\\"'))
    lines += ['"\\x0a"', '"\\x0d\\x0a"', '","']
    with open(os.path.join(FUZZ, "request.dict"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")


def main():
    examples = example_outputs()
    run_seeds(examples)
    sweep_seeds(examples)
    measurement_seeds()
    dictionary()
    for t in ["run_request", "sweep_request", "measurement"]:
        d = os.path.join(FUZZ, "corpus", t)
        print(f"{t}: {len(os.listdir(d))} files in fuzz/corpus/{t}")


if __name__ == "__main__":
    main()
