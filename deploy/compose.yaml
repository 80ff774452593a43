# excavator-dyn on one host:  docker compose -f deploy/compose.yaml up -d --build
#
# The limits below are the same values as deploy/k8s/configmap.yaml (ci/validate-deploy.sh
# fails when the two drift apart); the comments there say why each value was chosen.
name: excavator-dyn

services:
  excavator-dyn:
    build:
      context: ..
      dockerfile: Dockerfile
    image: excavator-dyn:local
    # ENTRYPOINT and CMD come from the image (serve --addr 0.0.0.0:8080).
    ports:
      - "8080:8080"
    environment:
      EXCAVATOR_DYN_LOG_FORMAT: "json"
      EXCAVATOR_DYN_MAX_BODY_BYTES: "8388608"
      EXCAVATOR_DYN_MAX_SAMPLES: "1000000"
      EXCAVATOR_DYN_MAX_DOFS: "20000"
      EXCAVATOR_DYN_MAX_RUN_MEMORY_BYTES: "268435456"
      EXCAVATOR_DYN_MAX_STEPS: "1000000"
      EXCAVATOR_DYN_MAX_WALL_TIME_S: "60"
      EXCAVATOR_DYN_MAX_CONCURRENT_RUNS: "2"
      EXCAVATOR_DYN_MAX_QUEUED_RUNS: "256"
      EXCAVATOR_DYN_MAX_QUEUE_WAIT_S: "10"
      EXCAVATOR_DYN_DRAIN_TIMEOUT_S: "20"
      EXCAVATOR_DYN_DRAIN_GRACE_S: "0"
      EXCAVATOR_DYN_MAX_T_END_S: "3600"
      # From the shell or an .env file beside this one, comma-separated; empty (the
      # default here) means no API key and no CORS origin: the service drops empty entries.
      EXCAVATOR_DYN_API_KEYS: "${EXCAVATOR_DYN_API_KEYS:-}"
      EXCAVATOR_DYN_CORS_ORIGINS: "${EXCAVATOR_DYN_CORS_ORIGINS:-}"
    # Liveness, as in the image's HEALTHCHECK: /readyz would read "unhealthy" during a
    # normal drain.
    healthcheck:
      test: ["CMD", "curl", "--fail", "--silent", "--show-error", "--max-time", "2", "-o", "/dev/null", "http://127.0.0.1:8080/healthz"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 5s
    # The service writes nothing to disk, so the root filesystem is read-only and there is
    # no tmpfs.
    read_only: true
    user: "10001:10001"
    cap_drop: [ALL]
    security_opt:
      - no-new-privileges:true
    restart: unless-stopped
    # Longer than the whole stop: EXCAVATOR_DYN_DRAIN_TIMEOUT_S (20 s) + the wait for aborted
    # streams (the stall timeout, 5 s, + 2 s) + 1 s runtime shutdown = 28 s: SIGTERM starts
    # the drain, Docker sends SIGKILL only after this.
    stop_signal: SIGTERM
    stop_grace_period: 30s
    # Same sizing as the Kubernetes Deployment (see the comment there): a run takes a few
    # ms of one core, a streamed 10^6-sample run stays under 64 MiB RSS.
    deploy:
      resources:
        reservations:
          cpus: "0.5"
          memory: 64M
        limits:
          cpus: "2"
          memory: 768M
          pids: 256
