# Two himap replicas sharing one PostgreSQL database: any replica answers for
# any session (it passes the request to the replica that holds it), a
# replica that dies has its sessions taken over by the other within
# sessions.lease_seconds (6), and one that is stopped hands them over at once.
#   docker compose -f deploy/compose/replicas.yml up --build
# Replica A on localhost:8080 (gRPC 50051), replica B on localhost:8081
# (gRPC 50052); try
#   docker compose -f deploy/compose/replicas.yml kill himap-a
# under a running session and follow it on B.
name: himap-replicas
x-himap: &himap
  build:
    context: ../..
    dockerfile: Dockerfile
  image: himap:local
  depends_on:
    postgres:
      condition: service_healthy
  stop_grace_period: 30s
  restart: unless-stopped
x-env: &env
  HIMAP_SERVER__LISTEN: 0.0.0.0:8080
  HIMAP_SERVER__OPS_LISTEN: 0.0.0.0:9090
  HIMAP_SERVER__GRPC_LISTEN: 0.0.0.0:50051
  HIMAP_LOG__FORMAT: json
  # Loopback-published trial: no token, said on purpose (see docker-compose.yml).
  HIMAP_SERVER__AUTH: none
  # A trial password; a real deployment reads the URL from a secret.
  HIMAP_SESSIONS__STORE: postgres://himap:himap-trial@postgres:5432/himap
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: himap
      POSTGRES_PASSWORD: himap-trial
      POSTGRES_DB: himap
    volumes:
      - himap-postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "himap", "-d", "himap"]
      interval: 2s
      retries: 30

  himap-a:
    <<: *himap
    environment:
      <<: *env
      # Where replica B reaches this one.
      HIMAP_SESSIONS__ADVERTISE: http://himap-a:8080
      HIMAP_SESSIONS__ADVERTISE_GRPC: http://himap-a:50051
    ports:
      - "127.0.0.1:8080:8080"
      - "127.0.0.1:50051:50051"

  himap-b:
    <<: *himap
    environment:
      <<: *env
      HIMAP_SESSIONS__ADVERTISE: http://himap-b:8080
      HIMAP_SESSIONS__ADVERTISE_GRPC: http://himap-b:50051
    ports:
      - "127.0.0.1:8081:8080"
      - "127.0.0.1:50052:50051"

volumes:
  himap-postgres:
