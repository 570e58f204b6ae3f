# Voluntary disruptions (node drains, upgrades) take at most one pod at a time; its streams
# drain on SIGTERM while the others serve.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: amp-serve
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app: amp-serve
