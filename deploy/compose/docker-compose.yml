# himap serve with Prometheus scraping it and Grafana showing deploy/grafana/himap.json.
#   docker compose -f deploy/compose/docker-compose.yml up --build
# API on localhost:8080, gRPC on localhost:50051, metrics on :9090 (inside the network), Prometheus on
# localhost:9091, Grafana on localhost:3000.
# Fine-tuned models: drop `*.safetensors` files into deploy/compose/models/ and
# restart the service; they are served beside the image's default model
# (README, Service: `[models]`, GET /v1/models).
name: himap
services:
  himap:
    build:
      context: ../..
      dockerfile: Dockerfile
    image: himap:local
    environment:
      HIMAP_SERVER__LISTEN: 0.0.0.0:8080
      HIMAP_SERVER__OPS_LISTEN: 0.0.0.0:9090
      HIMAP_SERVER__GRPC_LISTEN: 0.0.0.0:50051
      HIMAP_LOG__FORMAT: json
      HIMAP_MODELS__DIR: /models
      # A trial on one machine: the ports below are published on the host's
      # loopback only, so no token, said on purpose (himap refuses to serve
      # on 0.0.0.0 without a token otherwise). Set HIMAP_SERVER__AUTH: token
      # and HIMAP_SERVER__AUTH_TOKEN before publishing them further.
      HIMAP_SERVER__AUTH: none
    volumes:
      - ./models:/models:ro
      # The embedded session store: `docker compose restart himap` (or a
      # crash) takes the sessions up again where they were.
      - himap-sessions:/var/lib/himap
    ports:
      - "127.0.0.1:8080:8080"
      - "127.0.0.1:50051:50051"
    stop_grace_period: 30s
    restart: unless-stopped

  prometheus:
    image: prom/prometheus:v3.5.0
    command:
      - --config.file=/etc/prometheus/prometheus.yml
      - --storage.tsdb.retention.time=7d
    volumes:
      - ./prometheus.yml:/etc/prometheus/prometheus.yml:ro
    ports:
      - "127.0.0.1:9091:9090"
    depends_on:
      - himap

  grafana:
    image: grafana/grafana:12.1.0
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./grafana-datasource.yml:/etc/grafana/provisioning/datasources/himap.yml:ro
      - ./grafana-dashboards.yml:/etc/grafana/provisioning/dashboards/himap.yml:ro
      - ../grafana:/var/lib/grafana/dashboards/himap:ro
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      - prometheus

volumes:
  himap-sessions:
