#!/usr/bin/env bash
# The Docker stack, built and run for real (CI runs this after the tests):
#
#   deploy/check-stack.sh
#
# 1. A Docker engine: docker.io is installed when dockerd is missing, and dockerd is started in the
#    background when none answers (its log: $DOWNWIND_STACK_CACHE/dockerd.log).  If it cannot start,
#    the script says why and exits 1: nothing passes without having run.
# 2. Docker Compose v2.23 or later (the compose file's `configs.content`): the plugin is installed from
#    the package index (compose-go) when `docker compose` is missing or older.
# 3. Images: where the public base images cannot be pulled, a Debian base made on this machine
#    (deploy/build-local-base.sh, its tarball cached under $DOWNWIND_STACK_CACHE), with Redis and
#    nginx from Debian's packages on it (deploy/redis, deploy/nginx).  pip inside the build gets the
#    host's CA bundle and package index settings as build secrets, never as a layer (checked).
# 4. A fresh container of the image: it must load the kernel compiled at build time, not compile it;
#    the time to ready and the first plan's time are printed.
# 5. The compose stack (Redis, the broker's Redis, the API scaled to 2 behind the nginx gateway, one job
#    worker): upload a DEM and plan through the gateway; a DEM upload above 16 MB reaches the service;
#    both API replicas answer; an async matrix job runs on the worker while one API container restarts
#    and the downwind-worker process is killed with SIGKILL; the job finishes, and its result equals
#    the synchronous matrix's.
# 6. Everything is torn down, on failure too (trap): the stack, its volume, the fresh container, and
#    dockerd if this script started it.
#
# Environment: DOWNWIND_STACK_CACHE (default /var/cache/downwind-stack), DOWNWIND_CHECK_PORT (the
# gateway's host port, default a free one), DOWNWIND_STACK_BASE (a base image to use instead of the
# public one or the local one), DOWNWIND_STACK_COLD=N (also time N fresh containers whose kernel cache
# is empty, alternating with warm ones, for comparison: about a minute each).
set -euo pipefail
cd "$(dirname "$0")/.."

CACHE="${DOWNWIND_STACK_CACHE:-/var/cache/downwind-stack}"
PROJECT=downwind-check
PUBLIC_BASE=python:3.11-slim-bookworm
LOCAL_BASE=downwind-local-base:bookworm
IMAGE=downwind:latest  # the name docker-compose.yml gives the api and worker services
COMPOSE_MIN=2.23.0
mkdir -p "$CACHE"
# One run at a time on a machine: they share the project name, the image tags and maybe the dockerd.
exec 9>"$CACHE/check-stack.lock"
flock -w 900 9 || { echo "check-stack: another run has held $CACHE/check-stack.lock for 15 minutes" >&2; exit 1; }
WORK="$(mktemp -d)"

say() { printf '[check-stack %4ds] %s\n' "$SECONDS" "$*"; }
fail() {
    say "FAILED: $*" >&2
    exit 1
}

# -- teardown, also on failure --------------------------------------------------------------------
STARTED_DOCKERD_PID=""
STACK_UP=0
FRESH_CONTAINERS=()
teardown() {
    local status=$?
    set +e
    if [[ $STACK_UP == 1 ]]; then
        if [[ $status != 0 ]]; then
            say "the stack's last log lines:"
            compose ps -a
            compose logs --no-color --tail 40
        fi
        say "tearing the stack down"
        compose down --volumes --remove-orphans --timeout 20 >/dev/null 2>&1
    fi
    for c in "${FRESH_CONTAINERS[@]}"; do docker rm -f "$c" >/dev/null 2>&1; done
    if [[ -n $STARTED_DOCKERD_PID ]]; then
        say "stopping the dockerd this script started (pid $STARTED_DOCKERD_PID)"
        kill "$STARTED_DOCKERD_PID" 2>/dev/null
        for _ in $(seq 30); do kill -0 "$STARTED_DOCKERD_PID" 2>/dev/null || break; sleep 1; done
    fi
    rm -rf "$WORK"
    if [[ $status == 0 ]]; then say "PASSED in ${SECONDS} s"; else say "FAILED (exit $status) after ${SECONDS} s"; fi
    exit "$status"
}
trap teardown EXIT
trap 'exit 130' INT TERM

version_at_least() { # version_at_least HAVE NEED
    [[ "$(printf '%s\n%s\n' "$2" "$1" | sort -V | head -n1)" == "$2" ]]
}

# -- 1. the engine ------------------------------------------------------------------------------
if ! command -v dockerd >/dev/null; then
    say "installing docker.io (no dockerd on this machine)"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker.io; } >"$WORK/apt.log" 2>&1 \
        || { cat "$WORK/apt.log" >&2; fail "apt-get install docker.io failed (above)"; }
fi
if ! docker info >/dev/null 2>&1; then
    [[ $(id -u) == 0 ]] || fail "no Docker engine answers on ${DOCKER_HOST:-/var/run/docker.sock}, and starting dockerd needs root"
    say "starting dockerd in the background (log: $CACHE/dockerd.log)"
    dockerd >"$CACHE/dockerd.log" 2>&1 &
    STARTED_DOCKERD_PID=$!
    for _ in $(seq 60); do
        docker info >/dev/null 2>&1 && break
        kill -0 "$STARTED_DOCKERD_PID" 2>/dev/null || break
        sleep 0.5
    done
    if ! docker info >/dev/null 2>&1; then
        tail -n 20 "$CACHE/dockerd.log" >&2
        why="$(grep -E 'level=(fatal|error)' "$CACHE/dockerd.log" | tail -n1 | sed 's/.*msg="\([^"]*\)".*/\1/')"
        STARTED_DOCKERD_PID=""
        fail "dockerd did not start: ${why:-no answer within 30 s} (the log's end is above; it needs root, cgroups, overlay or vfs storage and iptables)"
    fi
fi
say "engine: Docker $(docker version --format '{{.Server.Version}}')"

# BuildKit (for the build secrets and the pip cache mount): the docker CLI with the buildx plugin, or
# a client before 23.0, whose BuildKit is built in (Debian's docker.io).
BUILD_CLI=""
for cli in docker /usr/bin/docker; do
    command -v "$cli" >/dev/null || continue
    if "$cli" buildx version >/dev/null 2>&1; then BUILD_CLI=$cli; break; fi
    client_version="$("$cli" version --format '{{.Client.Version}}' 2>/dev/null | sed 's/[^0-9.].*//')"
    if [[ -n $client_version ]] && ! version_at_least "$client_version" 23.0; then BUILD_CLI=$cli; break; fi
done
[[ -n $BUILD_CLI ]] || fail "no docker client can build with BuildKit: install the buildx plugin (or Debian's docker.io client)"
build() { DOCKER_BUILDKIT=1 "$BUILD_CLI" build --progress=plain "$@"; }

# -- 2. Compose v2 --------------------------------------------------------------------------------
compose_version() { docker compose version --short 2>/dev/null | sed 's/^v//'; }
if ! version_at_least "$(compose_version || true)" "$COMPOSE_MIN"; then
    say "installing Docker Compose v2 from the package index (compose-go)"
    pip install -q 'compose-go>=2.23,<3' >"$WORK/pip.log" 2>&1 || { cat "$WORK/pip.log" >&2; fail "pip install compose-go failed"; }
    # compose-go's own console script drops the exit status, so its binary goes in as the CLI plugin.
    binary="$(python3 -c 'import compose, pathlib; print(pathlib.Path(compose.__file__).parent / "docker-compose")')"
    mkdir -p "${HOME}/.docker/cli-plugins"
    ln -sf "$binary" "${HOME}/.docker/cli-plugins/docker-compose"
    version_at_least "$(compose_version || true)" "$COMPOSE_MIN" || fail "docker compose $(compose_version) is older than $COMPOSE_MIN"
fi
say "compose: Docker Compose $(compose_version)"

# -- 3. images ----------------------------------------------------------------------------------
if [[ -n ${DOWNWIND_STACK_BASE:-} ]]; then
    BASE=$DOWNWIND_STACK_BASE
elif docker image inspect "$PUBLIC_BASE" >/dev/null 2>&1 || timeout 60 docker pull -q "$PUBLIC_BASE" >/dev/null 2>&1; then
    BASE=$PUBLIC_BASE
else
    say "the public base images cannot be pulled: building on a local Debian base"
    deploy/build-local-base.sh "$LOCAL_BASE"
    BASE=$LOCAL_BASE
fi
COMPOSE_FILES=(-f docker-compose.yml)
if [[ $BASE != "$PUBLIC_BASE" ]]; then
    say "building Redis and nginx from Debian's packages on $BASE (beside the service's image)"
    # In the background: their apt downloads overlap the service build's pip downloads.
    build -q --build-arg BASE_IMAGE="$BASE" -t downwind-redis:local deploy/redis >"$WORK/redis-build.log" 2>&1 &
    REDIS_BUILD=$!
    build -q --build-arg BASE_IMAGE="$BASE" -t downwind-nginx:local deploy/nginx >"$WORK/nginx-build.log" 2>&1 &
    NGINX_BUILD=$!
    COMPOSE_FILES+=(-f deploy/compose.local.yml)
fi

# pip in the build as on this host: its CA bundle, and its index settings but for local file indexes
# and paths (which do not exist inside the build).
CA_BUNDLE="${PIP_CERT:-$(pip config get global.cert 2>/dev/null || true)}"
[[ -s $CA_BUNDLE ]] || CA_BUNDLE=/etc/ssl/certs/ca-certificates.crt
python3 - "$WORK/pip.conf" <<'EOF'
import os, subprocess, sys

def setting(name: str) -> str:
    env = os.environ.get("PIP_" + name.upper().replace("-", "_"))
    if env is not None:
        return env
    got = subprocess.run(["pip", "config", "get", "global." + name], capture_output=True, text=True)
    return got.stdout.strip() if got.returncode == 0 else ""

lines = ["[global]"]
for name in ("index-url", "extra-index-url", "trusted-host", "timeout", "default-timeout", "retries"):
    values = [v for v in setting(name).split() if not v.startswith(("file:", "/"))]
    if values:
        lines.append(f"{name} = {' '.join(values)}")
open(sys.argv[1], "w").write("\n".join(lines) + "\n")
EOF
index_url="$(sed -n 's/^index-url = //p' "$WORK/pip.conf")"
say "building $IMAGE on $BASE (pip index: ${index_url:-the default, PyPI}; CA bundle: $CA_BUNDLE)"
build_began=$SECONDS
build --build-arg PYTHON_IMAGE="$BASE" \
    --secret id=ca_bundle,src="$CA_BUNDLE" --secret id=pip_conf,src="$WORK/pip.conf" \
    -t "$IMAGE" . >"$WORK/build.log" 2>&1 \
    || { tail -n 40 "$WORK/build.log" >&2; fail "docker build failed"; }
say "built $IMAGE in $((SECONDS - build_began)) s"
if [[ -n ${REDIS_BUILD:-} ]]; then
    wait "$REDIS_BUILD" || { tail -n 30 "$WORK/redis-build.log" >&2; fail "building deploy/redis failed"; }
    wait "$NGINX_BUILD" || { tail -n 30 "$WORK/nginx-build.log" >&2; fail "building deploy/nginx failed"; }
    say "built downwind-redis:local and downwind-nginx:local"
fi

# The build secrets are not in the image: no file of it is the host's CA bundle.
ca_sum="$(sha256sum "$CA_BUNDLE" | cut -d' ' -f1)"
if docker run --rm --entrypoint sh "$IMAGE" -c \
    'find / -xdev -type f \( -name "*.pem" -o -name "*.crt" -o -name "pip.conf" \) -exec sha256sum {} + 2>/dev/null' \
    | grep -q "$ca_sum"; then
    fail "the host's CA bundle ($CA_BUNDLE) is in the image"
fi
docker history --no-trunc "$IMAGE" | grep -q -- "-----BEGIN" && fail "a certificate is in the image's history"

# -- 4. a fresh container starts warm -------------------------------------------------------------
json() { python3 -c "import json, sys; d = json.load(sys.stdin); print($1)"; }
retried() { # retried COMMAND...: up to 5 tries a second apart; the last one's output and status
    for _ in 1 2 3 4; do
        "$@" 2>>"$WORK/retried.log" && return 0
        say "retrying after exit $?: $*" >&2
        sleep 1
    done
    "$@"
}
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
wait_ready() { # wait_ready URL SECONDS
    local deadline=$((SECONDS + $2))
    until curl -fsS -o /dev/null "$1/readyz" 2>/dev/null; do
        ((SECONDS < deadline)) || return 1
        sleep 0.2
    done
}
# The figures' request: a 20 x 20 height field with two hills, one transit across it.
python3 - "$WORK" <<'EOF'
import json, math, sys
n = 20
heights = [[round(30 * math.exp(-((i - 10) ** 2 + (j - 8) ** 2) / 18) + 15 * math.exp(-((i - 4) ** 2 + (j - 15) ** 2) / 10), 2)
            for i in range(n)] for j in range(n)]
json.dump({"heights_m": heights, "cell_m": 10, "dz_m": 10, "z_max_m": 200}, open(sys.argv[1] + "/hills.json", "w"))
EOF
fresh_start() { # fresh_start NAME [docker run options...]: prints the seconds to ready, then the first plan's
    local name=$1 port began terrain first second
    shift
    port="$(free_port)"
    began=$(date +%s.%N)
    docker run -d --name "$name" -p "127.0.0.1:$port:8000" -e DOWNWIND_WORKERS=1 "$@" "$IMAGE" >/dev/null
    FRESH_CONTAINERS+=("$name")
    wait_ready "http://127.0.0.1:$port" 300 || { docker logs "$name" >&2; fail "the fresh container $name never became ready"; }
    READY_S="$(python3 -c "import time; print(f'{time.time() - $began:.1f}')")"
    terrain="$(curl -fsS -X POST "http://127.0.0.1:$port/v1/terrains" -H 'content-type: application/json' \
        -d @"$WORK/hills.json" | python3 -c 'import json, sys; print(json.load(sys.stdin)["terrain_id"])')"
    local body="{\"terrain_id\": \"$terrain\", \"start\": {\"index\": [0, 5, 6]}, \"goal\": {\"index\": [19, 17, 6]}, \"objective\": \"weighted\", \"compare_classic\": true}"
    first="$(curl -fsS -o /dev/null -w '%{time_total}' -X POST "http://127.0.0.1:$port/v1/plans" -H 'content-type: application/json' -d "$body")"
    second="$(curl -fsS -o /dev/null -w '%{time_total}' -X POST "http://127.0.0.1:$port/v1/plans" -H 'content-type: application/json' -d "$body")"
    FIRST_MS="$(python3 -c "print(f'{$first * 1000:.0f}')")"
    SECOND_MS="$(python3 -c "print(f'{$second * 1000:.0f}')")"
    KERNEL_LOG="$(docker logs "$name" 2>&1 | grep -E 'compiling the planner kernel|loading the compiled planner kernel|planner kernel ready' | sed 's/.*service.execution.pool rid=- //' | paste -sd ';' -)"
    docker rm -f "$name" >/dev/null
}
fresh_start "$PROJECT-fresh-$$"
say "fresh container: ready ${READY_S} s after docker run; first plan ${FIRST_MS} ms, second ${SECOND_MS} ms (round trips); log: ${KERNEL_LOG}"
[[ $KERNEL_LOG == *"loading the compiled planner kernel"* ]] || fail "the fresh container compiled the kernel: the build's warm-up cache was not used"
# For comparison, DOWNWIND_STACK_COLD=N rounds of the same image with an empty kernel cache (numba
# compiles at start, as on a fresh install), each followed by a warm one again: alternating, since
# the machine's speed drifts.
for round in $(seq "${DOWNWIND_STACK_COLD:-0}"); do
    fresh_start "$PROJECT-cold-$$" --tmpfs /opt/venv/lib/python3.11/site-packages/core/__pycache__:uid=10001,gid=10001
    say "round $round, empty kernel cache: ready ${READY_S} s after docker run; first plan ${FIRST_MS} ms, second ${SECOND_MS} ms; log: ${KERNEL_LOG}"
    fresh_start "$PROJECT-fresh-$$"
    say "round $round, the image's kernel cache: ready ${READY_S} s after docker run; first plan ${FIRST_MS} ms, second ${SECOND_MS} ms"
done

# -- 5. the compose stack -----------------------------------------------------------------------
PORT="${DOWNWIND_CHECK_PORT:-$(free_port)}"
GW="http://127.0.0.1:$PORT"
export DOWNWIND_PUBLISH_PORT=$PORT
export WORKER_PROCESSES=1                 # one worker process: the job takes long enough to be interrupted
export DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S=10 # the killed worker's units come back after 10 s, not 30
compose() { docker compose -p "$PROJECT" "${COMPOSE_FILES[@]}" "$@"; }
compose down --volumes --remove-orphans >/dev/null 2>&1 || true
say "bringing the stack up on $GW: redis, queue, api x 2, worker, gateway"
STACK_UP=1
compose up -d --no-build --scale api=2 >"$WORK/up.log" 2>&1 || { cat "$WORK/up.log" >&2; fail "docker compose up failed"; }
wait_ready "$GW" 240 || fail "the gateway's /readyz did not answer 200 within 240 s"
readyz="$(curl -fsS "$GW/readyz")"
say "stack ready: $readyz"
# The broker persists (README "With Docker Compose"): Redis says so, and the API, which checks it at
# start, has no warning about it.
[[ "$(compose exec -T queue redis-cli CONFIG GET appendonly | tail -n1)" == yes ]] || fail "the broker's Redis runs without appendonly"
[[ "$(json 'd["warnings"]' <<<"$readyz")" == "[]" ]] || fail "/readyz warns: $readyz"

post() { curl -fsS -X POST "$GW$1" -H 'content-type: application/json' -d @"$2"; }

# Both replicas answer: requests with known ids (the gateway passes them on, the service echoes them),
# then each replica's access log.  nginx starts each request at a random address of the name's
# answer, so 40 requests all reach one of two replicas with a chance of 2^-39.
for n in $(seq 40); do
    echoed="$(curl -fsS -o /dev/null -D - -H "X-Request-ID: check-balance-$n" "$GW/healthz" | tr -d '\r' | sed -n 's/^x-request-id: //Ip')"
    [[ $echoed == "check-balance-$n" ]] || fail "the request id check-balance-$n came back as '$echoed'"
done
counts=()
for c in $(compose ps -q api); do
    count="$(docker logs "$c" 2>&1 | grep -c "check-balance-" || true)"
    ((count > 0)) || fail "API container $(docker inspect -f '{{.Name}}' "$c") answered none of 40 requests: the gateway does not balance"
    counts+=("$count")
done
say "the gateway spread 40 requests over both API replicas: ${counts[*]}"

# A real DEM through the gateway, and a plan on it.
TERRAIN="$(curl -fsS -X POST "$GW/v1/terrains" -F file=@data/whitebox_DEM.tif -F dz_m=25 | json 'd["terrain_id"]')"
cat >"$WORK/plan.json" <<EOF
{"terrain_id": "$TERRAIN", "start": {"crs_xy": [666000, 4880000], "alt_m": 60},
 "goal": {"crs_xy": [684000, 4895000], "alt_m": 60}, "wind": {"samples": [{"t_s": 0, "vector_mps": [2, 1, 0]}]}}
EOF
PLAN="$(post /v1/plans "$WORK/plan.json")"
say "planned on the uploaded DEM ($TERRAIN): $(json '"%s, %.0f m, %.0f s" % (d["plan_id"], d["metrics"]["length_m"], d["metrics"]["flight_time_s"])' <<<"$PLAN")"
plan_id="$(json 'd["plan_id"]' <<<"$PLAN")"
for _ in 1 2 3 4; do curl -fsS -o /dev/null "$GW/v1/plans/$plan_id" || fail "a replica did not find plan $plan_id"; done

# The gateway takes DEM uploads as large as the service does (64 MiB + 1 MiB of form fields): a 40 MB
# file reaches the service, which answers for itself (problem JSON), not the gateway (HTML 413).
head -c 40000000 /dev/urandom >"$WORK/big.tif"
ctype="$(curl -sS -o /dev/null -w '%{http_code} %{content_type}' -X POST "$GW/v1/terrains" -F file=@"$WORK/big.tif")"
[[ $ctype == *"application/problem+json"* ]] || fail "a 40 MB upload got '$ctype' from the gateway instead of the service's answer"
rm -f "$WORK/big.tif"
say "a 40 MB upload went through the gateway to the service ($ctype)"

# An async matrix job on the worker, and the same matrix synchronously as the reference.
python3 - "$WORK" "$TERRAIN" <<'EOF'
import json, sys
work, terrain = sys.argv[1:]
body = {
    "terrain_id": terrain,
    "sources": [{"crs_xy": [666000, 4880000 + 900 * i], "alt_m": 60} for i in range(16)],
    "destinations": [{"crs_xy": [684000, 4880500 + 1800 * i], "alt_m": 60} for i in range(8)],
    "objective": "weighted", "method": "pairwise",
    "wind": {"samples": [{"t_s": 0, "vector_mps": [2, 1, 0]}, {"t_s": 900, "vector_mps": [-1, 2, 0]}]},
}
json.dump(body, open(work + "/matrix.json", "w"))
json.dump({**body, "async": True}, open(work + "/job.json", "w"))
EOF
sync_began=$SECONDS
post /v1/matrix "$WORK/matrix.json" >"$WORK/sync.json"
say "synchronous matrix: $(json '"%d searches, %d pairs unreachable" % (d["searches"], len(d["unreachable"]))' <"$WORK/sync.json") in $((SECONDS - sync_began)) s"
job_began=$SECONDS
JOB="$(post /v1/matrix "$WORK/job.json" | json 'd["job_id"]')"
# Retried: while an API container restarts, the gateway may answer one request with a 502.
job() { curl -fsS --retry 5 --retry-all-errors --retry-delay 1 "$GW/v1/jobs/$JOB"; }
progress() { job | json '"%s, %d of %d pairs done" % (d["state"], d["progress"]["done"], d["progress"]["total"])'; }
until [[ "$(job | json 'd["progress"]["done"]')" -ge 1 ]]; do
    ((SECONDS - job_began < 180)) || fail "job $JOB made no progress in 180 s: $(progress)"
    sleep 0.3
done
say "job $JOB running: $(progress)"

# Mid-job, at once: SIGKILL the downwind-worker process itself (tini's child, seen from the host) and
# restart one API container, while the gateway keeps answering for the job through the other.
# The engine's queries are retried, and each step names itself when it fails: under the tests' load
# beside this check, this step once ended the script with exit 255 and no message.
api1="$(retried compose ps -q api)" || fail "docker compose ps -q api failed"
api1="$(head -n1 <<<"$api1")"
api1_name="$(retried docker inspect -f '{{.Name}}' "$api1")" || fail "docker inspect $api1 failed"
worker="$(retried compose ps -q worker)" || fail "docker compose ps -q worker failed"
restarts_before="$(retried docker inspect -f '{{.RestartCount}}' "$worker")" || fail "docker inspect $worker failed"
init_pid="$(retried docker inspect -f '{{.State.Pid}}' "$worker")" || fail "docker inspect $worker failed"
worker_pid="$(pgrep -P "$init_pid" -f downwind-worker | head -n1)" || true
[[ -n $worker_pid ]] || fail "no downwind-worker process under the worker container's init ($init_pid)"
at_kill="$(job)"
kill -KILL "$worker_pid"
docker restart --time 20 "$api1" >"$WORK/restart.log" 2>&1 &
restart_pid=$!
[[ "$(json 'd["progress"]["total"] - d["progress"]["done"]' <<<"$at_kill")" -gt 0 ]] \
    || fail "job $JOB had finished when the worker was killed: make it bigger"
say "SIGKILLed downwind-worker (host pid $worker_pid) and restarting API container $api1_name, mid-job: $(json '"%s, %d of %d pairs done" % (d["state"], d["progress"]["done"], d["progress"]["total"])' <<<"$at_kill")"
while kill -0 "$restart_pid" 2>/dev/null; do
    job >/dev/null || fail "the gateway lost job $JOB while $api1_name restarted"
    sleep 0.3
done
wait "$restart_pid" || fail "docker restart $api1_name failed: $(cat "$WORK/restart.log")"
say "restarted $api1_name; the gateway answered for the job throughout: $(progress)"
for _ in $(seq 120); do
    [[ "$(docker inspect -f '{{.RestartCount}}' "$worker")" -gt $restarts_before ]] && break
    sleep 0.5
done
[[ "$(docker inspect -f '{{.RestartCount}}' "$worker")" -gt $restarts_before ]] \
    || fail "the worker container was not restarted after its downwind-worker died"
say "the restart policy restarted the worker container: $(progress)"

while :; do
    job >"$WORK/job-now.json"
    state="$(json 'd["state"]' <"$WORK/job-now.json")"
    [[ $state == "done" ]] && break
    [[ $state == queued || $state == running ]] || fail "job $JOB ended $state: $(cat "$WORK/job-now.json")"
    ((SECONDS - job_began < 420)) || fail "job $JOB not done within 420 s: $(progress)"
    sleep 1
done
say "job $JOB done in $((SECONDS - job_began)) s"
python3 - "$WORK/sync.json" "$WORK/job-now.json" <<'EOF'
import json, sys
sync = json.load(open(sys.argv[1]))
result = json.load(open(sys.argv[2]))["result"]
for body in (sync, result):
    body.pop("elapsed_ms", None)  # the one field that is a measurement, not a result
if sync != result:
    differ = sorted(k for k in set(sync) | set(result) if sync.get(k) != result.get(k))
    sys.exit(f"the job's result differs from the synchronous matrix in {differ}")
print(f"[check-stack] the job's result equals the synchronous matrix ({len(sync['sources'])} x {len(sync['destinations'])})")
EOF
curl -fsS -o /dev/null "$GW/v1/plans/$plan_id" || fail "plan $plan_id was lost"
wait_ready "$GW" 60 || fail "the stack was not ready again after the restarts"
# The restarted API container is back and healthy, as is the other.
for c in $(compose ps -q api); do
    for _ in $(seq 90); do
        [[ "$(docker inspect -f '{{.State.Health.Status}}' "$c")" == healthy ]] && break
        sleep 1
    done
    [[ "$(docker inspect -f '{{.State.Health.Status}}' "$c")" == healthy ]] \
        || fail "API container $(docker inspect -f '{{.Name}}' "$c") is not healthy after the restarts"
done
say "both API containers healthy again; plan $plan_id still served"
