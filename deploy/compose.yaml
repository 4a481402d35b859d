# somtrack with its surroundings, for a try-out on one machine:
#
#   docker compose -f deploy/compose.yaml up --build                 # service, NATS, relay, Prometheus, Grafana
#   docker compose -f deploy/compose.yaml --profile tryout up --build # ... plus a synthetic DTrack replay
#
# Then: viewer http://localhost:8765/ (service) and http://localhost:8766/ (relay, fed via NATS),
# Prometheus http://localhost:9090/, Grafana http://localhost:3000/ (dashboard "somtrack").
#
# A real DTrack controller sends UDP to this host's port 5000 (published below as 5000/udp). For
# multicast output (SOMTRACK_MULTICAST), replace `ports:` of `somtrack` by `network_mode: host`:
# multicast does not cross Docker's bridge network.
name: somtrack

services:
  somtrack:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    image: somtrack:latest
    command: ["serve", "--config", "/etc/somtrack/somtrack.toml"]
    environment:
      SOMTRACK_UDP: "0.0.0.0:5000"
      SOMTRACK_HTTP: "0.0.0.0:8765"
      SOMTRACK_NATS: "nats://nats:4222"
      SOMTRACK_ALLOWED_ORIGINS: "*"
    volumes:
      - ./somtrack.toml:/etc/somtrack/somtrack.toml:ro
    ports:
      - "5000:5000/udp"
      - "8765:8765/tcp"
    depends_on:
      - nats
    restart: unless-stopped

  # Synthetic subject (replay emulates the DTrack controller), only with --profile tryout.
  replay:
    image: somtrack:latest
    pull_policy: never  # built by the somtrack service above
    profiles: ["tryout"]
    command: ["replay", "synth:walk", "--to", "somtrack:5000", "--loop"]
    healthcheck:
      disable: true  # no HTTP port; the image's check is for serve/relay
    depends_on:
      - somtrack
    restart: unless-stopped

  nats:
    image: nats:2.10-alpine
    command: ["--http_port", "8222"]
    ports:
      - "4222:4222/tcp"
    restart: unless-stopped

  # The same /ws API on another port, fed through NATS (as on another machine).
  relay:
    image: somtrack:latest
    pull_policy: never  # built by the somtrack service above
    command: ["relay", "--nats", "nats://nats:4222", "--http", "0.0.0.0:8765"]
    ports:
      - "8766:8765/tcp"
    depends_on:
      - nats
      - somtrack
    restart: unless-stopped

  prometheus:
    image: prom/prometheus:v2.53.0
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
    ports:
      - "9090:9090/tcp"
    restart: unless-stopped

  grafana:
    image: grafana/grafana:11.1.0
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: "Viewer"
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: "/var/lib/grafana/dashboards/somtrack.json"
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/var/lib/grafana/dashboards:ro
    ports:
      - "3000:3000/tcp"
    depends_on:
      - prometheus
    restart: unless-stopped
