# Prometheus scrape config for compose.yaml: the service (and the relay) every 5 s.
# With a token set (SOMTRACK_TOKEN), add `authorization: {credentials: <token>}` to each job.
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: somtrack
    metrics_path: /metrics
    static_configs:
      - targets: ["somtrack:8765"]
        labels:
          role: service
  - job_name: somtrack-relay
    metrics_path: /metrics
    static_configs:
      - targets: ["relay:8765"]
        labels:
          role: relay
