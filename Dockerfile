# Downwind planning service.
#   docker build -t downwind .
#   docker run --rm -p 8000:8000 downwind            # embedded in-memory store
#   docker run --rm -p 8000:8000 -e DOWNWIND_REDIS_URL=redis://host:6379/0 downwind
#   docker run --rm -e DOWNWIND_REDIS_URL=redis://host:6379/0 downwind downwind-worker   # async job worker
# Settings are DOWNWIND_* environment variables (see the README's settings table).

ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# --- build: wheels for the service distribution "downwind" (packages core, service) and its deps ---
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
# pyproject.toml names README.md as the long description, so the build needs it.
COPY pyproject.toml README.md ./
COPY core ./core
COPY service ./service
RUN pip wheel --no-cache-dir --wheel-dir /wheels .

# --- runtime: slim, no compilers, non-root ---
FROM ${PYTHON_IMAGE} AS runtime
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    # numba writes its compiled-kernel cache here: it must be writable by the runtime user,
    # and it is filled at build time (below) so the first plan does not pay the compile.
    NUMBA_CACHE_DIR=/home/downwind/.cache/numba \
    DOWNWIND_HOST=0.0.0.0 \
    DOWNWIND_PORT=8000
RUN groupadd --system --gid 10001 downwind \
    && useradd --system --uid 10001 --gid downwind --create-home --home-dir /home/downwind downwind
COPY --from=build /wheels /wheels
RUN pip install --no-cache-dir --no-index --find-links=/wheels /wheels/downwind-*.whl \
    && rm -rf /wheels

# Numeric, so that Kubernetes' runAsNonRoot can verify it.
USER 10001:10001
WORKDIR /home/downwind
# Warm the numba cache as the runtime user: compile the search kernel once on the paper's terrain.
RUN mkdir -p "$NUMBA_CACHE_DIR" \
    && python -c "from core import voxelise, plan; from core.scenarios import hilly_heights; t = voxelise(hilly_heights()); plan(t, (0, 5, 6), (20, 17, 17))"

EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('DOWNWIND_PORT', '8000'), timeout=3)"]
CMD ["python", "-m", "service"]
