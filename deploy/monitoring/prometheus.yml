# Prometheus scrape configuration for AMP Serve.
# - amp-serve-pods: every pod annotated prometheus.io/scrape=true (deploy/k8s/deployment.yaml).
# - amp-serve-local: a server started with `cargo run --release -p amp-server` on this machine.
global:
  scrape_interval: 5s
  evaluation_interval: 15s

scrape_configs:
  - job_name: amp-serve-pods
    kubernetes_sd_configs:
      - role: pod
    relabel_configs:
      - source_labels: [__meta_kubernetes_pod_annotation_prometheus_io_scrape]
        action: keep
        regex: "true"
      - source_labels: [__meta_kubernetes_pod_annotation_prometheus_io_path]
        action: replace
        target_label: __metrics_path__
        regex: (.+)
      - source_labels: [__address__, __meta_kubernetes_pod_annotation_prometheus_io_port]
        action: replace
        regex: ([^:]+)(?::\d+)?;(\d+)
        replacement: $1:$2
        target_label: __address__
      - source_labels: [__meta_kubernetes_pod_name]
        target_label: pod

  - job_name: amp-serve-local
    static_configs:
      - targets: ["localhost:8080"]
