# Downwind planning service.
#   docker build -t downwind .
#   docker run --rm -p 8000:8000 downwind            # embedded in-memory store
#   docker run --rm -p 8000:8000 -e DOWNWIND_REDIS_URL=redis://host:6379/0 downwind
#   docker run --rm --restart unless-stopped -e DOWNWIND_REDIS_URL=redis://host:6379/0 downwind downwind-worker
# Settings are DOWNWIND_* environment variables (see the README's settings table).
#
# Any Debian-based image with python3 and python3-venv serves as the base (the build makes its own
# venv), e.g. one built locally where registries cannot be reached (deploy/build-local-base.sh):
#   docker build --build-arg PYTHON_IMAGE=downwind-local-base:bookworm -t downwind .
# Behind a TLS-inspecting proxy or with a private package index, hand pip the CA bundle and its
# configuration as build secrets: they are mounted for the one RUN that installs, never stored in a layer.
#   docker build --secret id=ca_bundle,src=/etc/ssl/certs/ca-certificates.crt \
#                --secret id=pip_conf,src=pip.conf -t downwind .

ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# --- build: the service distribution "downwind" (packages core, service) and its deps, in a venv ---
FROM ${PYTHON_IMAGE} AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
# pyproject.toml names README.md as the long description, so the build needs it.
COPY pyproject.toml README.md ./
COPY core ./core
COPY service ./service
# The pip cache mount survives between builds on one machine (downloads are not repeated); it is not
# part of the image.
RUN --mount=type=cache,target=/root/.cache/pip \
    --mount=type=secret,id=ca_bundle \
    --mount=type=secret,id=pip_conf \
    if [ -s /run/secrets/ca_bundle ]; then export PIP_CERT=/run/secrets/ca_bundle; fi \
    && if [ -s /run/secrets/pip_conf ]; then export PIP_CONFIG_FILE=/run/secrets/pip_conf; fi \
    && python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install /src

# --- runtime: slim, no compilers, non-root ---
FROM ${PYTHON_IMAGE} AS runtime
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    DOWNWIND_HOST=0.0.0.0 \
    DOWNWIND_PORT=8000
# tini is PID 1: it forwards SIGTERM to the service or downwind-worker, reaps the processes they
# leave behind, and exits with its child's status, so that a killed or crashed process ends the
# container and the restart policy (docker-compose.yml, `docker run --restart`) starts a new one.
RUN apt-get update \
    && apt-get install -y --no-install-recommends tini=0.19.* \
    && rm -rf /var/lib/apt/lists/*
RUN groupadd --system --gid 10001 downwind \
    && useradd --system --uid 10001 --gid downwind --create-home --home-dir /home/downwind downwind
COPY --from=build /opt/venv /opt/venv
# numba caches the compiled kernels beside core/'s sources (core/__pycache__), which is where the
# service looks to say whether it loads or compiles them (service.execution.pool.kernel_cached): that one
# folder belongs to the runtime user; the rest of the venv stays root's.
RUN install -d -o 10001 -g 10001 /opt/venv/lib/python3.11/site-packages/core/__pycache__

# Numeric, so that Kubernetes' runAsNonRoot can verify it.
USER 10001:10001
WORKDIR /home/downwind
# Compile every kernel specialisation the service's workers load at start (execution.process.warm), as the
# runtime user, so a fresh container's first plan loads them from the cache instead of compiling.
RUN python -c "from service.execution import pool, process; process.warm(); assert pool.kernel_cached()"

EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('DOWNWIND_PORT', '8000'), timeout=3)"]
ENTRYPOINT ["tini", "--"]
CMD ["python", "-m", "service"]
