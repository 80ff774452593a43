# Runs are CPU-bound, so CPU is the load signal. 70 % of the 500m request leaves headroom
# for the time a new replica takes to become ready (a second or two).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: excavator-dyn
  labels:
    app.kubernetes.io/name: excavator-dyn
    app.kubernetes.io/component: api
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: excavator-dyn
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    # Scale down slowly: a removed replica drains its runs for up to 20 s.
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 60
