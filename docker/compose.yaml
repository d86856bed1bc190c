# PostgreSQL + coordinator (API + runner + Ray head) + N Ray workers.
#   docker compose -f docker/compose.yaml up --build --scale worker=4
# Settings come from the environment (or an .env file beside this one); see docs/cluster.md.
services:
  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: ${POSTGRES_USER:-catgait}
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-catgait}
      POSTGRES_DB: ${POSTGRES_DB:-catgait}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U $${POSTGRES_USER} -d $${POSTGRES_DB}"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  coordinator:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: catgait:latest
    depends_on:
      postgres:
        condition: service_healthy
    environment:
      CATGAIT_DB_URL: postgresql://${POSTGRES_USER:-catgait}:${POSTGRES_PASSWORD:-catgait}@postgres:5432/${POSTGRES_DB:-catgait}
      CATGAIT_API_TOKEN: ${CATGAIT_API_TOKEN:-}
      CATGAIT_LEASE_SECONDS: ${CATGAIT_LEASE_SECONDS:-60}
      # Ray token auth: set RAY_AUTH_MODE=token and RAY_AUTH_TOKEN (same value for every service)
      RAY_AUTH_MODE: ${RAY_AUTH_MODE:-disabled}
      RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:-}
    # The Ray head runs in this container (0 CPUs of its own by default: rollouts go to workers).
    entrypoint: ["sh", "-c"]
    command:
      - >-
        ray start --head --port=6379 --num-cpus=${HEAD_CPUS:-0} --dashboard-host=0.0.0.0 --disable-usage-stats &&
        exec catgait serve --host 0.0.0.0 --port 8000 --ray-address 127.0.0.1:6379
    ports:
      - "127.0.0.1:${CATGAIT_PORT:-8000}:8000"
    shm_size: "2gb"
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/healthz"]
      interval: 15s
      timeout: 5s
      start_period: 60s
      retries: 5
    restart: unless-stopped

  worker:
    image: catgait:latest
    depends_on:
      coordinator:
        condition: service_healthy
    environment:
      RAY_AUTH_MODE: ${RAY_AUTH_MODE:-disabled}
      RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:-}
    command: ["worker", "--address", "coordinator:6379", "--cpus", "${WORKER_CPUS:-2}"]
    shm_size: "2gb"
    healthcheck:
      test: ["CMD", "ray", "status", "--address", "coordinator:6379"]
      interval: 30s
      timeout: 10s
      start_period: 30s
      retries: 3
    restart: unless-stopped

volumes:
  pgdata:
