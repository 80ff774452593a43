# The service's limits, as the environment variables `excavator-dyn serve` reads (each is
# also a flag: EXCAVATOR_DYN_MAX_SAMPLES is --max-samples). The Deployment takes them with
# envFrom, and GET /v1/limits publishes what is in force. deploy/compose.yaml carries the
# same values; ci/validate-deploy.sh checks both against a running binary.
apiVersion: v1
kind: ConfigMap
metadata:
  name: excavator-dyn-limits
  labels:
    app.kubernetes.io/name: excavator-dyn
    app.kubernetes.io/component: api
data:
  # 8 MiB: the default machine's request is a few KiB; a 20 000-DOF sparse model (M, F,
  # K as triplets, ~10^5 non-zeros) is ~3.7 MB of JSON.
  EXCAVATOR_DYN_MAX_BODY_BYTES: "8388608"
  # 10^6 samples: the largest run measured to stream under 64 MiB RSS (README,
  # performance), i.e. within the memory request.
  EXCAVATOR_DYN_MAX_SAMPLES: "1000000"
  # 20 000 DOFs: large sparse models go the partial path (the lowest modes, O(nnz + k n)
  # memory). What a run may cost is held by the estimate below, not by the DOF count: a
  # dense run (~404 n² bytes) is refused above ~790 DOFs, a 20 000-DOF chain (~170 MiB
  # estimated, ~12 s) is admitted.
  EXCAVATOR_DYN_MAX_DOFS: "20000"
  # 256 MiB: the estimated peak of one run (src/budget.rs) must leave room for
  # EXCAVATOR_DYN_MAX_CONCURRENT_RUNS (2) of them, the preparation budget (192 MiB) and
  # the server (~36 MiB) within the 768 Mi container limit; a run estimated above it, or
  # above EXCAVATOR_DYN_MAX_WALL_TIME_S, gets 422 before any work.
  EXCAVATOR_DYN_MAX_RUN_MEMORY_BYTES: "268435456"
  EXCAVATOR_DYN_MAX_STEPS: "1000000"
  # The library default, kept visible here; max_samples bounds the output anyway.
  EXCAVATOR_DYN_MAX_T_END_S: "3600"
  # Shorter than the library default (120 s): one run should not hold a replica for long;
  # longer studies go to the sweep Job, which has no HTTP client waiting.
  EXCAVATOR_DYN_MAX_WALL_TIME_S: "60"
  # Runs are CPU-bound on one core each: two per replica match the 2-CPU limit; more load
  # is the HPA's to absorb by adding replicas.
  EXCAVATOR_DYN_MAX_CONCURRENT_RUNS: "2"
  # A run or modes request that finds both busy waits (in arrival order) instead of
  # getting 503 at once: a client that retries at once would otherwise keep the cores busy
  # with refusals (bench/README.md, load). At most 256 wait, 10 s each, 32 MiB of bodies.
  EXCAVATOR_DYN_MAX_QUEUED_RUNS: "256"
  EXCAVATOR_DYN_MAX_QUEUE_WAIT_S: "10"
  # On SIGTERM, how long runs in flight may go on. The Deployment's
  # terminationGracePeriodSeconds (35) must exceed its preStop sleep (5) + this + 8 s, or
  # the kubelet kills runs the drain is still finishing (ci/validate-deploy.sh checks).
  EXCAVATOR_DYN_DRAIN_TIMEOUT_S: "20"
  # The grace during which /readyz fails but everything is still served: the preStop
  # sleep (5 s) already gives the endpoints that time, so none here (a stop's total stays
  # 5 + 0 + 20 + the stall timeout (5 s) and 2 s for final events + 1 s = 33 s, within 35 s).
  EXCAVATOR_DYN_DRAIN_GRACE_S: "0"
