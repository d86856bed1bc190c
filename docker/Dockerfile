# One image for the coordinator (API + runner + Ray head) and the Ray workers.
# Build from the repository root:  docker build -f docker/Dockerfile -t catgait .
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    RAY_USAGE_STATS_ENABLED=0

# libgl/libglib: PyBullet's TinyRenderer for dashboard replays; curl for health checks.
RUN apt-get update \
    && apt-get install -y --no-install-recommends curl libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/catgait
# CPU-only PyTorch first, pinned (a bare "torch" would pull a multi-GB CUDA build).
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu

COPY pyproject.toml README.md ./
COPY catgait_core ./catgait_core
COPY workers ./workers
COPY service ./service
COPY db ./db
RUN pip install . \
    && useradd --create-home --uid 1000 catgait
USER 1000
WORKDIR /home/catgait
EXPOSE 8000 6379 8265

HEALTHCHECK --interval=15s --timeout=5s --start-period=60s --retries=5 \
    CMD ["curl", "-fsS", "http://127.0.0.1:8000/healthz"]

ENTRYPOINT ["catgait"]
CMD ["serve", "--host", "0.0.0.0"]
