# Downwind with Redis, behind one port.  Needs Docker Compose v2.23 or later (`configs.content`);
# Debian's docker-compose 1.29 rejects this file.
#
#   docker compose up --build -d                  # one API container, http://127.0.0.1:8000
#   docker compose up --build -d --scale api=3    # three API containers, still http://127.0.0.1:8000
#   docker compose up -d --scale worker=3         # three job workers (downwind-worker, async jobs)
#
# Scaling: the api containers publish no host port (a fixed host port cannot be shared by several
# replicas).  The "gateway" nginx publishes the one port (DOWNWIND_PUBLISH_PORT, default 8000) and
# balances over every api replica: its proxy_pass names the api through a variable, so nginx asks
# Docker's DNS (127.0.0.11), which answers the name "api" with all replicas' addresses, again every
# 10 s, and starts each request at a random one of them (trying the next on an error); replicas added
# or removed by a later `--scale` are picked up without restarting the gateway.  This works on any
# nginx (Debian's 1.22 too); an upstream's `server ... resolve` would need 1.27.3.
# All replicas share terrains and plans through Redis, so any replica can answer any request.
# Each replica runs DOWNWIND_WORKERS planner processes: replicas x workers should not exceed the cores.
#
# Without access to an image registry, deploy/check-stack.sh builds every image on a local Debian
# base and runs this file with deploy/compose.local.yml on top.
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
  # and an accepted job survives a restart of this Redis: every write goes to the append-only file
  # on the volume, flushed to disk each second (a crash of the machine loses at most the last second).
  queue:
    image: redis:7.4-alpine
    command: ["redis-server", "--maxmemory-policy", "noeviction", "--appendonly", "yes",
              "--appendfsync", "everysec", "--save", ""]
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
      DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S: ${DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S:-30}
      DOWNWIND_API_KEYS: ${DOWNWIND_API_KEYS:-}
      # Only the gateway reaches the API here: its X-Forwarded-For names the client.
      DOWNWIND_FORWARDED_ALLOW_IPS: "*"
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
  # Supervised: the image's PID 1 (tini) ends the container when downwind-worker dies (SIGKILL, OOM
  # killer, crash), and `restart: unless-stopped` starts it again; the dead worker's units go to a
  # live worker once its heartbeat is DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S old.
  worker:
    build: .
    image: downwind:latest
    command: ["downwind-worker", "--shutdown-timeout-s", "60"]
    environment:
      DOWNWIND_REDIS_URL: redis://redis:6379/0
      DOWNWIND_BROKER_URL: redis://queue:6379/0
      DOWNWIND_WORKERS: ${WORKER_PROCESSES:-2}
      DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S: ${DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S:-30}
      DOWNWIND_LOG_LEVEL: ${DOWNWIND_LOG_LEVEL:-info}
    depends_on:
      redis:
        condition: service_healthy
      queue:
        condition: service_healthy
    # No HTTP port: the image's HEALTHCHECK (GET /healthz) does not apply.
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
      # The client's X-Request-ID goes through (the service echoes it), else nginx makes one.
      map $$http_x_request_id $$downwind_request_id {
          default $$http_x_request_id;
          "" $$request_id;
      }
      server {
          listen 8080;
          # The service takes a DEM upload (multipart) of DOWNWIND_MAX_UPLOAD_BYTES (64 MiB) plus 1 MiB
          # of form fields, and other bodies up to DOWNWIND_MAX_BODY_BYTES (16 MiB): the gateway lets
          # the largest through and the service answers 413, as problem JSON, for what exceeds its limit.
          client_max_body_size 65m;
          # Slow clients are the gateway's to bound before a replica sees them: headers (the service
          # has no header timeout of its own), then the body, which nginx takes whole first.
          client_header_timeout 10s;
          client_body_timeout 30s;  # = DOWNWIND_BODY_TIMEOUT_S
          send_timeout 30s;
          keepalive_timeout 5s;  # = DOWNWIND_KEEP_ALIVE_S
          proxy_request_buffering on;
          location / {
              set $$downwind_api http://api:8000;
              proxy_pass $$downwind_api;
              proxy_set_header Host $$host;
              proxy_set_header X-Request-ID $$downwind_request_id;
              # One trusted hop: the client's own address, which it cannot forge (the rate limits count it).
              proxy_set_header X-Forwarded-For $$remote_addr;
              proxy_read_timeout 90s;  # above the service's largest search deadline (30 s)
              proxy_next_upstream error timeout http_502;
          }
      }
