# Server settings as AMP_* environment variables (each is also an amp-server flag; see
# `amp-server --help`). Changing one needs a rollout: `kubectl rollout restart deploy/amp-serve`.
apiVersion: v1
kind: ConfigMap
metadata:
  name: amp-serve
data:
  AMP_QUEUE_CAPACITY: "64"
  AMP_MAX_ACTIVE_SEQUENCES: "4096"
  AMP_MAX_PREFILL_SCENES: "8"
  AMP_MAP_CACHE_MIB: "256"
  AMP_MAP_TOKEN_CACHE: "16384"
  AMP_RETRY_AFTER_S: "1"
  # Below the pod's terminationGracePeriodSeconds, so drained streams finish before SIGKILL.
  AMP_DRAIN_TIMEOUT_S: "30"
  # Connection hygiene on both ports (see deploy/README.md, "Connections").
  AMP_MAX_CONNECTIONS: "1024"
  AMP_HEADER_TIMEOUT_S: "10"
  AMP_IDLE_TIMEOUT_S: "300"
  AMP_BODY_TIMEOUT_S: "30"
  AMP_KEEPALIVE_S: "30"
  # HTTP bodies held at once, MiB: well inside the pod's memory limit.
  AMP_BODY_BUDGET_MIB: "256"
  # The pod's cgroup holds only this server, so its computing threads can run under
  # SCHED_IDLE: async workers (refusals, probes, streamed steps) take a core from them at once.
  AMP_COMPUTE_IDLE: "true"
  # Secure by default in the cluster: bearer tokens from the amp-serve-keys Secret (see
  # deploy/README.md, "Security"), metrics on their own port for the scraper.
  AMP_API_KEYS: /etc/amp/keys/keys
  AMP_ADMIN_ADDR: 0.0.0.0:9090
  AMP_LOG_FORMAT: json
