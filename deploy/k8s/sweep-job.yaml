# One sweep, split four ways: pod i runs `excavator-dyn sweep /config/sweep.json --shard i/4`,
# the cases k with k mod 4 = i, and writes NDJSON to stdout: a `sweep` header, one `case`
# line per case (with its index and values) and a `sweep_summary`. The four pods' `case`
# lines together are the whole sweep's:
#
#   for i in 0 1 2 3; do
#     kubectl logs --tail=-1 \
#       -l batch.kubernetes.io/job-name=excavator-dyn-sweep,batch.kubernetes.io/job-completion-index=$i
#   done > sweep.ndjson
#
# A Job's pod template is immutable and a finished Job does not run again: to rerun,
# `kubectl delete job excavator-dyn-sweep` and apply again.
apiVersion: batch/v1
kind: Job
metadata:
  name: excavator-dyn-sweep
  labels:
    app.kubernetes.io/name: excavator-dyn
    app.kubernetes.io/component: sweep
spec:
  completionMode: Indexed
  # N = 4 shards. The "/4" in args below must equal completions.
  completions: 4
  parallelism: 4
  # Retry a failed shard on its own (twice) without failing or rerunning the others.
  backoffLimitPerIndex: 2
  # A whole sweep of the default machine takes seconds; this only bounds a stuck one.
  activeDeadlineSeconds: 3600
  # Keep the finished pods (and so their logs) for a day, then clean up.
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: excavator-dyn
        app.kubernetes.io/component: sweep
    spec:
      restartPolicy: Never
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: sweep
          image: excavator-dyn:0.1.0
          imagePullPolicy: IfNotPresent
          # $(JOB_COMPLETION_INDEX) is expanded by the kubelet from the variable below.
          args: ["sweep", "/config/sweep.json", "--shard", "$(JOB_COMPLETION_INDEX)/4"]
          env:
            # The Job controller sets this for Indexed Jobs too; spelled out so that the
            # $(...) reference above visibly has a source.
            - name: JOB_COMPLETION_INDEX
              valueFrom:
                fieldRef:
                  fieldPath: metadata.annotations['batch.kubernetes.io/job-completion-index']
          # No limits ConfigMap here: `sweep` checks its cases against the library's default
          # limits (max_sweep_cases among them); the EXCAVATOR_DYN_* variables are `serve`'s.
          # A shard runs its cases on one worker thread per CPU (the default of `--jobs`,
          # which reads the container's CPU limit): one core, a few ms per case (README,
          # performance), and well under 64 MiB.
          resources:
            requests:
              cpu: 500m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 256Mi
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            runAsGroup: 10001
            privileged: false
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
            seccompProfile:
              type: RuntimeDefault
          volumeMounts:
            - name: sweep
              mountPath: /config
              readOnly: true
      volumes:
        - name: sweep
          configMap:
            name: excavator-dyn-sweep
