# The HTTP service. Namespace-agnostic: apply with -n, or set `namespace:` in an overlay.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: excavator-dyn
  labels:
    app.kubernetes.io/name: excavator-dyn
    app.kubernetes.io/component: api
spec:
  # The HPA's minimum; the HPA owns the count from then on (kubectl apply resets it to 2
  # until the HPA's next sync).
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: excavator-dyn
      app.kubernetes.io/component: api
  strategy:
    type: RollingUpdate
    rollingUpdate:
      # Never below the current count during a rollout (the PDB covers node drains).
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: excavator-dyn
        app.kubernetes.io/component: api
    spec:
      # The service calls no Kubernetes API.
      automountServiceAccountToken: false
      # Longer than the whole stop: preStop (5 s) + EXCAVATOR_DYN_DRAIN_TIMEOUT_S (20 s in
      # the ConfigMap) + the wait for aborted streams to send their last event (the stall
      # timeout, 5 s, + 2 s) + 1 s runtime shutdown = 33 s; SIGKILL comes only after this.
      terminationGracePeriodSeconds: 35
      securityContext:
        # uid/gid 10001 is the image's `excavator` user (Dockerfile).
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # Spread the replicas over nodes, so that losing a node keeps one (PDB minAvailable 1).
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: excavator-dyn
              app.kubernetes.io/component: api
      containers:
        - name: excavator-dyn
          image: excavator-dyn:0.1.0
          imagePullPolicy: IfNotPresent
          # The image's ENTRYPOINT is the binary; these are its CMD, spelled out.
          args: ["serve", "--addr", "0.0.0.0:8080"]
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
          env:
            - name: EXCAVATOR_DYN_LOG_FORMAT
              value: json
            # Optional: without the Secret the variable is unset and /v1/* is open. With it,
            # /v1/* wants `Authorization: Bearer <key>` (several keys: comma-separated, for
            # rotation); /healthz, /readyz and /metrics stay open for the probes.
            #   kubectl create secret generic excavator-dyn-api-keys --from-literal=keys=KEY
            - name: EXCAVATOR_DYN_API_KEYS
              valueFrom:
                secretKeyRef:
                  name: excavator-dyn-api-keys
                  key: keys
                  optional: true
          envFrom:
            - configMapRef:
                name: excavator-dyn-limits
          # Sized from the README's performance section: a default run takes a few ms of
          # one core, and streaming a 10^6-sample run (EXCAVATOR_DYN_MAX_SAMPLES) stays
          # under 64 MiB RSS. The request is one run's steady state; the limit leaves room
          # for EXCAVATOR_DYN_MAX_CONCURRENT_RUNS (2) runs at once on their own cores at
          # the largest estimated peak EXCAVATOR_DYN_MAX_RUN_MEMORY_BYTES admits (256 MiB:
          # a 20 000-DOF sparse run, or a ~790-DOF dense one), the preparation budget
          # (192 MiB) and the server after load (~36 MiB): ~740 MiB.
          resources:
            requests:
              cpu: 500m
              memory: 64Mi
            limits:
              cpu: "2"
              memory: 768Mi
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            runAsGroup: 10001
            privileged: false
            allowPrivilegeEscalation: false
            # The service writes nothing to disk: no emptyDir is needed.
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
            seccompProfile:
              type: RuntimeDefault
          # The binary is up within milliseconds; allow 30 s for a slow node anyway before
          # liveness takes over.
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 1
            timeoutSeconds: 1
            failureThreshold: 30
          # /readyz turns 503 while draining, so the endpoint leaves the Service first.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          # /healthz answers 200 while the process serves, even while draining or busy
          # with EXCAVATOR_DYN_MAX_CONCURRENT_RUNS runs, so liveness never kills a replica
          # for being loaded.
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          lifecycle:
            # Endpoint removal reaches kube-proxy and ingresses a moment after SIGTERM
            # would; keep accepting for 5 s so no new connection is refused, then drain.
            preStop:
              exec:
                command: ["sleep", "5"]
