# Downwind with Redis, behind one port.
#
#   docker compose up --build -d                  # one API container, http://127.0.0.1:8000
#   docker compose up --build -d --scale api=3    # three API containers, still http://127.0.0.1:8000
#   docker compose up -d --scale worker=3         # three job workers (downwind-worker, async jobs)
#
# Scaling: the api containers publish no host port (a fixed host port cannot be shared by several
# replicas).  The "gateway" nginx publishes the one port (DOWNWIND_PUBLISH_PORT, default 8000) and
# balances over every api replica: its upstream uses `server api:8000 resolve`, so nginx re-reads
# Docker's DNS (127.0.0.11), which answers the name "api" with all replicas' addresses, every 10 s;
# replicas added or removed by a later `--scale` are picked up without restarting the gateway.
# All replicas share terrains and plans through Redis, so any replica can answer any request.
# Each replica runs DOWNWIND_WORKERS planner processes: replicas x workers should not exceed the cores.
#
# Settings: every DOWNWIND_* variable of the service (README's table) can be set below or in .env.

name: downwind

services:
  redis:
    image: redis:7.4-alpine
    # A cache, not a database: bounded memory, least-recently-used keys evicted first, no persistence.
    command: ["redis-server", "--maxmemory", "${REDIS_MAXMEMORY:-512mb}", "--maxmemory-policy", "allkeys-lru",
              "--save", "", "--appendonly", "no"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s
    restart: unless-stopped

  # The job broker (dramatiq) and the job records: unlike the cache above, nothing may be evicted,
  # and an accepted job survives a restart of this Redis (append-only file on a volume).
  queue:
    image: redis:7.4-alpine
    command: ["redis-server", "--maxmemory-policy", "noeviction", "--appendonly", "yes", "--save", ""]
    volumes:
      - queue-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s
    restart: unless-stopped

  api:
    build: .
    image: downwind:latest
    environment:
      DOWNWIND_HOST: 0.0.0.0
      DOWNWIND_PORT: "8000"
      DOWNWIND_REDIS_URL: redis://redis:6379/0
      DOWNWIND_BROKER_URL: redis://queue:6379/0
      DOWNWIND_WORKERS: ${DOWNWIND_WORKERS:-2}
      DOWNWIND_API_KEYS: ${DOWNWIND_API_KEYS:-}
      DOWNWIND_LOG_LEVEL: ${DOWNWIND_LOG_LEVEL:-info}
    expose:
      - "8000"
    depends_on:
      redis:
        condition: service_healthy
      queue:
        condition: service_healthy
    # The image's HEALTHCHECK (GET /healthz) marks each replica healthy.
    restart: unless-stopped
    stop_grace_period: 70s  # the service lets in-flight plans finish for up to 60 s on SIGTERM

  # Job workers: the units of async batches and matrices.  `--scale worker=N` for more; each runs
  # DOWNWIND_WORKERS planner processes.  SIGTERM lets the units in hand finish (up to 60 s here).
  worker:
    build: .
    image: downwind:latest
    command: ["downwind-worker", "--shutdown-timeout-s", "60"]
    environment:
      DOWNWIND_REDIS_URL: redis://redis:6379/0
      DOWNWIND_BROKER_URL: redis://queue:6379/0
      DOWNWIND_WORKERS: ${WORKER_PROCESSES:-2}
      DOWNWIND_LOG_LEVEL: ${DOWNWIND_LOG_LEVEL:-info}
    depends_on:
      redis:
        condition: service_healthy
      queue:
        condition: service_healthy
    # No HTTP port: the image's HEALTHCHECK (GET /healthz) does not apply; the restart policy covers crashes.
    healthcheck:
      disable: true
    restart: unless-stopped
    stop_grace_period: 70s

  gateway:
    image: nginx:1.27-alpine
    ports:
      - "${DOWNWIND_PUBLISH_PORT:-8000}:8080"
    configs:
      - source: nginx_conf
        target: /etc/nginx/conf.d/default.conf
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8080/healthz"]
      interval: 15s
      timeout: 5s
      retries: 3
    restart: unless-stopped

volumes:
  queue-data:

configs:
  nginx_conf:
    content: |
      resolver 127.0.0.11 valid=10s ipv6=off;
      upstream downwind_api {
          zone downwind_api 64k;
          server api:8000 resolve;
      }
      server {
          listen 8080;
          client_max_body_size 16m;   # DOWNWIND_MAX_BODY_BYTES' default; the service answers 413 above it
          location / {
              proxy_pass http://downwind_api;
              proxy_set_header Host $$host;
              proxy_set_header X-Request-ID $$request_id;
              proxy_set_header X-Forwarded-For $$proxy_add_x_forwarded_for;
              proxy_read_timeout 90s;  # above the service's largest search deadline (30 s)
              proxy_next_upstream error timeout http_502;
          }
      }
