# One image for the API and the workers: `reachgrasp serve` (the default command) and `reachgrasp worker`.
# Build it yourself from the repository root:  docker build -f docker/Dockerfile -t reachgrasp .
# The install steps are the README's "Install for the service and workers" block (a test keeps them equal).
FROM python:3.11-slim

# libgomp1: the OpenMP runtime numba's threading layer and pinocchio load; curl: the health check.
RUN apt-get update && apt-get install -y --no-install-recommends libgomp1 curl && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 10001 reachgrasp && mkdir -p /data /opt/numba-cache \
    && chown reachgrasp:reachgrasp /data /opt/numba-cache

# NUMBA_CACHE_DIR is baked: the kernels are compiled once at build time (reachgrasp warmup below), so a new
# container starts planning at full speed. The data volume holds meshes, scenes, jobs, results and caches.
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/opt/numba-cache \
    REACHGRASP_DATA_DIR=/data \
    REACHGRASP_HOST=0.0.0.0 \
    REACHGRASP_PORT=8000 \
    PATH=/opt/venv/bin:$PATH

WORKDIR /src
COPY . /src
RUN python3 -m venv /opt/venv
RUN /opt/venv/bin/pip install '.[service,workers]'

USER reachgrasp
RUN /opt/venv/bin/reachgrasp warmup --robot fetch --robot staubli_barrett

WORKDIR /home/reachgrasp
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8000/healthz || exit 1
CMD ["reachgrasp", "serve"]
