# Scale on CPU: the inference thread and its pool keep a busy pod near its CPU limit. A queue
# based metric (amp_queue_size through a Prometheus adapter) reacts earlier where one exists.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: amp-serve
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: amp-serve
  minReplicas: 2
  maxReplicas: 16
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
