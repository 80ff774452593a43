"""Cross-file checks of the deployment files, for ci/validate-deploy.sh.

The schema validators (hadolint, kubernetes-validate) check each file on its own; this
checks that the files agree with one another and with the running binary:

  static            compose structure, and the Dockerfile, compose file and manifests agree
  runtime-env       print the container's environment (Dockerfile ENV + limits ConfigMap),
                    one KEY=VALUE per line
  argv PORT         print the container's argv (ENTRYPOINT + CMD, port replaced), one per line
  limits FILE       check a GET /v1/limits body against the ConfigMap
  logs FILE         check the server's stderr: JSON lines, and the fields that the limits
                    ConfigMap sets but /v1/limits does not publish
  sweep BASE|-      check the sweep ConfigMap (and its base against `excavator-dyn example`)
  sweep-json OUT    write the ConfigMap's sweep.json to OUT
  shards F0 F1 ...  check the Job's shards' stdout: every case exactly once

Each check prints what it checked; a failure exits 1 with the reason.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
DOCKERFILE = ROOT / "Dockerfile"
COMPOSE = ROOT / "deploy" / "compose.yaml"
K8S = ROOT / "deploy" / "k8s"

# A stop, after SIGTERM: the drain grace (/readyz fails, everything still served), the drain
# (runs in flight go on, up to the drain timeout), then the open streams are ended and the
# service waits for them up to the stall timeout + 2 s (src/service/mod.rs: stall_timeout +
# ABORT_GRACE; 5 s + 2 s = 7 s with the defaults of src/service/config.rs), and the runtime
# takes about 1 s to shut down. The ConfigMap's values are used where it sets them.
DEFAULT_DRAIN_GRACE_S = 5.0
DEFAULT_STALL_TIMEOUT_S = 5.0
ABORT_GRACE_S = 2.0
RUNTIME_SHUTDOWN_S = 1.0


def stop_budget_s(limits: dict[str, str]) -> tuple[float, str]:
    """The longest a stop takes after SIGTERM (before any preStop), and how it adds up."""
    grace = as_number(limits.get("EXCAVATOR_DYN_DRAIN_GRACE_S", str(DEFAULT_DRAIN_GRACE_S)))
    drain = as_number(limits["EXCAVATOR_DYN_DRAIN_TIMEOUT_S"])
    stall = as_number(limits.get("EXCAVATOR_DYN_STALL_TIMEOUT_S", str(DEFAULT_STALL_TIMEOUT_S)))
    total = grace + drain + stall + ABORT_GRACE_S + RUNTIME_SHUTDOWN_S
    return total, (f"drain grace {grace:g} + drain {drain:g} + stall {stall:g} + {ABORT_GRACE_S:g} "
                   f"+ {RUNTIME_SHUTDOWN_S:g} s")

# ConfigMap keys that /v1/limits does not publish, and where they are checked instead.
NOT_IN_LIMITS = {
    "EXCAVATOR_DYN_MAX_CONCURRENT_RUNS": "the `listening` log line",
    "EXCAVATOR_DYN_DRAIN_TIMEOUT_S": "the `draining` log line",
}

failures: list[str] = []


def fail(msg: str) -> None:
    failures.append(msg)
    print(f"  FAIL {msg}")


def ok(msg: str) -> None:
    print(f"  ok   {msg}")


def check(cond: bool, msg: str) -> bool:
    (ok if cond else fail)(msg)
    return cond


def done() -> None:
    if failures:
        print(f"deploy_checks: {len(failures)} check(s) failed", file=sys.stderr)
        sys.exit(1)


# ---------------------------------------------------------------------------------------
# Readers


def dockerfile_final_stage() -> dict:
    """ENTRYPOINT, CMD, ENV, USER, EXPOSE and HEALTHCHECK of the last stage."""
    lines: list[str] = []
    buf = ""
    for raw in DOCKERFILE.read_text(encoding="utf-8").splitlines():
        stripped = raw.strip()
        if stripped.startswith("#"):
            continue  # Docker drops comment lines, also inside a continuation.
        if stripped.endswith("\\"):
            buf += stripped[:-1] + " "
            continue
        buf += stripped
        if buf:
            lines.append(buf)
        buf = ""
    stage: dict = {}
    for line in lines:
        word, _, rest = line.partition(" ")
        word = word.upper()
        rest = rest.strip()
        if word == "FROM":
            stage = {"env": {}}
        elif word in ("ENTRYPOINT", "CMD"):
            stage[word.lower()] = json.loads(rest)
        elif word == "ENV":
            for m in re.finditer(r'(\w+)=("[^"]*"|\S+)', rest):
                stage["env"][m.group(1)] = m.group(2).strip('"')
        elif word == "USER":
            stage["user"] = rest
        elif word == "EXPOSE":
            stage["expose"] = [int(p.split("/")[0]) for p in rest.split()]
        elif word == "HEALTHCHECK":
            stage["healthcheck"] = json.loads(rest[rest.index("CMD") + 3 :].strip())
    return stage


def k8s_docs() -> dict[str, dict]:
    """Every manifest in deploy/k8s by `Kind/name`."""
    docs = {}
    for path in sorted(K8S.glob("*.yaml")):
        if path.name == "kustomization.yaml":
            continue
        for doc in yaml.safe_load_all(path.read_text(encoding="utf-8")):
            if doc:
                docs[f"{doc['kind']}/{doc['metadata']['name']}"] = doc
    return docs


def limits_configmap(docs: dict[str, dict]) -> dict[str, str]:
    return docs["ConfigMap/excavator-dyn-limits"]["data"]


def container(doc: dict) -> dict:
    return doc["spec"]["template"]["spec"]["containers"][0]


def as_number(text: str) -> float:
    return float(text)


# ---------------------------------------------------------------------------------------
# static


def check_compose(limits: dict[str, str], df: dict) -> None:
    print("compose (structure and agreement with the ConfigMap):")
    doc = yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))
    allowed_top = {"name", "services", "networks", "volumes", "configs", "secrets"}
    check(set(doc) <= allowed_top, f"top-level keys {sorted(doc)} are compose keys")
    check("version" not in doc, "no obsolete top-level `version`")
    svc = doc.get("services", {}).get("excavator-dyn")
    if not check(isinstance(svc, dict), "service `excavator-dyn` exists"):
        return
    build = svc.get("build", {})
    check(
        (COMPOSE.parent / build.get("context", ".") / build.get("dockerfile", "Dockerfile"))
        .resolve() == DOCKERFILE.resolve(),
        "build context and dockerfile resolve to the root Dockerfile",
    )
    check(any(str(p).endswith(":8080") for p in svc.get("ports", [])), "publishes container port 8080")
    hc = svc.get("healthcheck", {})
    check(hc.get("test", [None])[0] == "CMD" and hc.get("test")[1:] == df["healthcheck"],
          "healthcheck runs the same command as the image's HEALTHCHECK")
    check(svc.get("read_only") is True, "read-only root filesystem")
    check(svc.get("restart") in ("always", "unless-stopped", "on-failure"), f"restart policy {svc.get('restart')!r}")
    check(str(svc.get("user")) == df["user"], f"user {svc.get('user')!r} is the image's USER {df['user']!r}")
    check(svc.get("cap_drop") == ["ALL"], "drops all capabilities")
    check("no-new-privileges:true" in svc.get("security_opt", []), "no-new-privileges")
    res = svc.get("deploy", {}).get("resources", {})
    check({"cpus", "memory"} <= set(res.get("limits", {})), "CPU and memory limits")
    check({"cpus", "memory"} <= set(res.get("reservations", {})), "CPU and memory reservations")
    env = {k: str(v) for k, v in svc.get("environment", {}).items()}
    for key, value in limits.items():
        check(env.get(key) == value, f"{key}={env.get(key)!r} matches the ConfigMap ({value!r})")
    check(env.get("EXCAVATOR_DYN_LOG_FORMAT") == df["env"].get("EXCAVATOR_DYN_LOG_FORMAT"),
          "log format as in the image")
    grace = svc.get("stop_grace_period", "10s")
    m = re.fullmatch(r"(\d+)s", str(grace))
    stop, parts = stop_budget_s(limits)
    check(bool(m) and int(m.group(1)) > stop, f"stop_grace_period {grace} > {parts} = {stop:g} s")


def check_pod_security(where: str, pod: dict, df: dict) -> None:
    uid = int(df["user"].split(":")[0])
    psc = pod.get("securityContext", {})
    csc = pod["containers"][0].get("securityContext", {})
    check(psc.get("runAsNonRoot") is True and csc.get("runAsNonRoot") is True, f"{where}: runAsNonRoot")
    check(psc.get("runAsUser") == uid and csc.get("runAsUser") == uid, f"{where}: runAsUser {uid} (the image's USER)")
    check(csc.get("readOnlyRootFilesystem") is True, f"{where}: readOnlyRootFilesystem")
    check(csc.get("allowPrivilegeEscalation") is False, f"{where}: allowPrivilegeEscalation false")
    check(csc.get("capabilities", {}).get("drop") == ["ALL"], f"{where}: drops ALL capabilities")
    check(psc.get("seccompProfile", {}).get("type") == "RuntimeDefault", f"{where}: seccomp RuntimeDefault")
    check(pod.get("automountServiceAccountToken") is False, f"{where}: no service-account token")
    c = pod["containers"][0]
    check(c.get("image", "").split(":")[0] == "excavator-dyn", f"{where}: image excavator-dyn (set by kustomize `images`)")
    if where == "Deployment":
        check(any(e.get("configMapRef", {}).get("name") == "excavator-dyn-limits" for e in c.get("envFrom", [])),
              f"{where}: limits from ConfigMap excavator-dyn-limits")
    r = c.get("resources", {})
    check({"cpu", "memory"} <= set(r.get("requests", {})) and {"cpu", "memory"} <= set(r.get("limits", {})),
          f"{where}: CPU and memory requests and limits")


def check_k8s(docs: dict[str, dict], df: dict) -> None:
    print("Kubernetes manifests (agreement with one another and with the Dockerfile):")
    for name, doc in docs.items():
        check("namespace" not in doc["metadata"], f"{name}: namespace-agnostic")
    limits = limits_configmap(docs)
    dep = docs["Deployment/excavator-dyn"]
    pod = dep["spec"]["template"]["spec"]
    c = container(dep)
    labels = dep["spec"]["template"]["metadata"]["labels"]
    check(dep["spec"]["selector"]["matchLabels"].items() <= labels.items(), "Deployment selector matches its pods")
    check(dep["spec"].get("replicas") == 2, "Deployment: 2 replicas")
    check(c.get("args") == df["cmd"], f"Deployment args {c.get('args')} are the image's CMD")
    check("command" not in c, "Deployment keeps the image's ENTRYPOINT")
    port = {p["name"]: p["containerPort"] for p in c["ports"]}.get("http")
    check(port in df["expose"], f"containerPort {port} is EXPOSEd")
    check(f":{port}" in " ".join(c["args"]), "the server listens on the containerPort")
    check(c["readinessProbe"]["httpGet"]["path"] == "/readyz", "readiness on /readyz")
    check(c["livenessProbe"]["httpGet"]["path"] == "/healthz", "liveness on /healthz")
    check("startupProbe" in c, "startup probe")
    check_pod_security("Deployment", pod, df)
    env = {e["name"]: e for e in c.get("env", [])}
    check(env.get("EXCAVATOR_DYN_LOG_FORMAT", {}).get("value") == df["env"]["EXCAVATOR_DYN_LOG_FORMAT"],
          "Deployment log format as in the image")
    pre = c.get("lifecycle", {}).get("preStop", {}).get("exec", {}).get("command", [])
    pre_s = float(pre[-1]) if pre and pre[0] == "sleep" else 0.0
    stop, parts = stop_budget_s(limits)
    tgp = pod.get("terminationGracePeriodSeconds", 30)
    check(tgp > pre_s + stop,
          f"terminationGracePeriodSeconds {tgp} > preStop {pre_s:g} + {parts} = {pre_s + stop:g} s")

    svc = docs["Service/excavator-dyn"]
    check(svc["spec"].get("type", "ClusterIP") == "ClusterIP", "Service is ClusterIP")
    check(svc["spec"]["selector"].items() <= labels.items(), "Service selects the Deployment's pods")
    sp = svc["spec"]["ports"][0]
    check(sp["port"] == 80 and sp["targetPort"] in ("http", port), "Service port 80 -> http (8080)")

    hpa = docs["HorizontalPodAutoscaler/excavator-dyn"]
    ref = hpa["spec"]["scaleTargetRef"]
    check(ref["kind"] == "Deployment" and ref["name"] == "excavator-dyn", "HPA scales the Deployment")
    cpu = [m for m in hpa["spec"]["metrics"] if m["resource"]["name"] == "cpu"]
    check(bool(cpu) and cpu[0]["resource"]["target"]["averageUtilization"] == 70, "HPA on CPU 70 %")
    check(hpa["spec"]["minReplicas"] == dep["spec"]["replicas"], "HPA minimum = Deployment replicas")

    pdb = docs["PodDisruptionBudget/excavator-dyn"]
    check(pdb["spec"]["selector"]["matchLabels"].items() <= labels.items(), "PDB selects the Deployment's pods")
    check(pdb["spec"].get("minAvailable") == 1, "PDB minAvailable 1")
    check(pdb["spec"]["minAvailable"] < hpa["spec"]["minReplicas"], "PDB leaves room to evict one replica")

    job = docs["Job/excavator-dyn-sweep"]
    js = job["spec"]
    jc = container(job)
    check(js.get("completionMode") == "Indexed", "Job is Indexed")
    n = js.get("completions")
    check(n == 4 and js.get("parallelism") == 4, "Job: 4 completions, parallelism 4")
    check(jc.get("args") == ["sweep", "/config/sweep.json", "--shard", f"$(JOB_COMPLETION_INDEX)/{n}"],
          f"Job args are `sweep /config/sweep.json --shard $(JOB_COMPLETION_INDEX)/{n}`")
    jenv = {e["name"]: e for e in jc.get("env", [])}
    check("JOB_COMPLETION_INDEX" in jenv, "JOB_COMPLETION_INDEX is defined for the $(...) expansion")
    mounts = {m["name"]: m["mountPath"] for m in jc.get("volumeMounts", [])}
    vols = {v["name"]: v.get("configMap", {}).get("name") for v in js["template"]["spec"].get("volumes", [])}
    check(mounts.get("sweep") == "/config" and vols.get("sweep") == "excavator-dyn-sweep",
          "Job mounts ConfigMap excavator-dyn-sweep at /config")
    check("sweep.json" in docs["ConfigMap/excavator-dyn-sweep"]["data"], "sweep ConfigMap holds sweep.json")
    check_pod_security("Job", js["template"]["spec"], df)

    kust = yaml.safe_load((K8S / "kustomization.yaml").read_text(encoding="utf-8"))
    files = {p.name for p in K8S.glob("*.yaml")} - {"kustomization.yaml"}
    check(set(kust.get("resources", [])) == files, "kustomization lists every manifest, and only those")


def cmd_static() -> None:
    df = dockerfile_final_stage()
    print("Dockerfile (final stage):")
    check(df.get("entrypoint") == ["/usr/local/bin/excavator-dyn"], f"ENTRYPOINT {df.get('entrypoint')}")
    check(df.get("cmd", [None])[0] == "serve" and "--addr" in df.get("cmd", []), f"CMD {df.get('cmd')}")
    check(df.get("env", {}).get("EXCAVATOR_DYN_LOG_FORMAT") == "json", "ENV EXCAVATOR_DYN_LOG_FORMAT=json")
    check(df.get("user", "").split(":")[0] not in ("", "0", "root"), f"USER {df.get('user')} is not root")
    check(8080 in df.get("expose", []), "EXPOSE 8080")
    check("healthcheck" in df, "HEALTHCHECK")
    docs = k8s_docs()
    check_compose(limits_configmap(docs), df)
    check_k8s(docs, df)
    done()


# ---------------------------------------------------------------------------------------
# runtime


def cmd_runtime_env() -> None:
    df = dockerfile_final_stage()
    env = dict(df["env"])
    env.update(limits_configmap(k8s_docs()))
    for k, v in env.items():
        print(f"{k}={v}")


def cmd_argv(port: str) -> None:
    df = dockerfile_final_stage()
    argv = list(df["entrypoint"][1:]) + [a.replace(":8080", f":{port}") for a in df["cmd"]]
    for a in argv:
        print(a)


def cmd_limits(path: str) -> None:
    print("GET /v1/limits against the ConfigMap:")
    try:
        published = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        fail(f"/v1/limits body is JSON ({e})")
        done()
        return
    for key, value in limits_configmap(k8s_docs()).items():
        if key in NOT_IN_LIMITS:
            continue
        field = key.removeprefix("EXCAVATOR_DYN_").lower()
        got = published.get(field)
        check(got is not None and float(got) == as_number(value),
              f"{field} = {got} (ConfigMap {key}={value})")
    done()


def cmd_logs(path: str) -> None:
    print("server log (stderr) with EXCAVATOR_DYN_LOG_FORMAT=json:")
    lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip()]
    events = []
    for ln in lines:
        try:
            events.append(json.loads(ln))
        except ValueError:
            fail(f"log line is JSON: {ln[:120]!r}")
    check(bool(lines) and len(events) == len(lines), f"{len(lines)} log lines, all JSON objects")
    fields = [e.get("fields", {}) for e in events]
    limits = limits_configmap(k8s_docs())

    def first(message_start: str) -> dict | None:
        return next((f for f in fields if str(f.get("message", "")).startswith(message_start)), None)

    listening = first("listening on")
    want = limits["EXCAVATOR_DYN_MAX_CONCURRENT_RUNS"]
    check(listening is not None and str(listening.get("max_concurrent_runs")) == want,
          f"`listening` line has max_concurrent_runs={want} (from {NOT_IN_LIMITS['EXCAVATOR_DYN_MAX_CONCURRENT_RUNS']})")
    draining = first("draining")
    want = as_number(limits["EXCAVATOR_DYN_DRAIN_TIMEOUT_S"])
    check(draining is not None and float(draining.get("drain_timeout_s", -1)) == want,
          f"`draining` line has drain_timeout_s={want:g}")
    check(first("stopped") is not None, "`stopped` line after SIGTERM")
    done()


def cmd_sweep(base_path: str) -> None:
    print("sweep ConfigMap:")
    cm = k8s_docs()["ConfigMap/excavator-dyn-sweep"]
    try:
        sweep = json.loads(cm["data"]["sweep.json"])
    except ValueError as e:
        fail(f"sweep.json is JSON ({e})")
        done()
        return
    ok("sweep.json is JSON")
    vary = sweep.get("vary", {})
    check(list(vary) == ["/model/oil/temperature_c"], f"varies {list(vary)}")
    spec = vary.get("/model/oil/temperature_c", {})
    # A list, or {from, to, steps} with both ends included (src/sweep.rs).
    if isinstance(spec, dict):
        n = spec.get("steps", 0)
        values = [spec["from"] + i * (spec["to"] - spec["from"]) / (n - 1) for i in range(n)] if n > 1 else []
    else:
        values = list(spec)
    check(bool(values) and min(values) == 60 and max(values) == 100 and {80, 90} <= set(values),
          f"temperatures {values}: 60..100 degC with the paper's 80 and 90")
    base = sweep.get("base")
    if base_path == "-":
        placeholder = isinstance(base, str) and base.startswith("PLACEHOLDER")
        check(placeholder or isinstance(base, dict), "base is a request (or the marked placeholder)")
        if placeholder:
            print("  NOTE base is still the placeholder: `excavator-dyn example` is not available yet")
        done()
        return
    example = json.loads(Path(base_path).read_text(encoding="utf-8"))
    check(base == example, "base is `excavator-dyn example --temperature-c 80` (run deploy/render-sweep.sh)")
    oil = example.get("model", {}).get("oil", {})
    check("temperature_c" in oil, "the default machine's oil has temperature_c (the pointer resolves)")
    check("bulk_modulus_pa" not in oil and "viscosity_pa_s" not in oil,
          "E_u and eta are derived from the temperature, not given (else the sweep changes nothing)")
    done()


def cmd_sweep_json(out: str) -> None:
    """Write the sweep ConfigMap's sweep.json to OUT (what the Job mounts)."""
    Path(out).write_text(k8s_docs()["ConfigMap/excavator-dyn-sweep"]["data"]["sweep.json"], encoding="utf-8")


def cmd_shards(paths: list[str]) -> None:
    """The Job's shards' stdout, in index order: together, every case exactly once."""
    print(f"the sweep Job's {len(paths)} shards' outputs:")
    indices: list[int] = []
    total = None
    for i, path in enumerate(paths):
        lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip()]
        try:
            events = [json.loads(ln) for ln in lines]
        except ValueError as e:
            fail(f"shard {i}: every stdout line is JSON ({e})")
            continue
        kinds = [e.get("event") for e in events]
        check(kinds[:1] == ["sweep"] and kinds[-1:] == ["sweep_summary"],
              f"shard {i}: `sweep` header first, `sweep_summary` last ({len(events)} lines)")
        if events and events[0].get("event") == "sweep":
            total = events[0].get("total_cases", total)
        indices += [e["index"] for e in events if e.get("event") in ("case", "error") and "index" in e]
    check(total is not None and sorted(indices) == list(range(total)),
          f"case indices {sorted(indices)} are 0..{(total or 0) - 1}, each once")
    done()


def main(argv: list[str]) -> None:
    cmds = {
        "static": lambda: cmd_static(),
        "runtime-env": lambda: cmd_runtime_env(),
        "argv": lambda: cmd_argv(argv[2]),
        "limits": lambda: cmd_limits(argv[2]),
        "logs": lambda: cmd_logs(argv[2]),
        "sweep": lambda: cmd_sweep(argv[2]),
        "sweep-json": lambda: cmd_sweep_json(argv[2]),
        "shards": lambda: cmd_shards(argv[2:]),
    }
    if len(argv) < 2 or argv[1] not in cmds:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    cmds[argv[1]]()


if __name__ == "__main__":
    main(sys.argv)
