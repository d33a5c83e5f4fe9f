# Overrides over the image's config/default.toml (every key is documented there).
apiVersion: v1
kind: ConfigMap
metadata:
  name: himap-config
  labels:
    app.kubernetes.io/name: himap
data:
  himap.toml: |
    # What a pod may hold is bounded here; deployment.yaml's memory limit
    # is their sum (change both together).
    [limits]
    max_live_plans = 4
    max_plan_memory_mb = 512
    plan_deadline_seconds = 120
    # One search at a time on a 2-CPU pod; its state is bounded to 256 MiB
    # (measured: about 0.7-1.3x that in real growth while it runs; memory limit 3Gi).
    max_searches = 1
    search_memory_mb = 256

    [workers]
    inference_threads = 1
    torch_threads = 2
    cross_plan_batching = true

    [plans]
    max_retained_mb = 256

    [sessions]
    max_live = 2
    max_session_memory_mb = 2048

    [shutdown]
    drain_seconds = 20
