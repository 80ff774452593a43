# Voluntary disruptions (node drains, upgrades) keep at least one replica serving.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: excavator-dyn
  labels:
    app.kubernetes.io/name: excavator-dyn
    app.kubernetes.io/component: api
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: excavator-dyn
      app.kubernetes.io/component: api
