# trackdeg as a service: PostgreSQL (Prefect's database and the hotspot store), a Prefect
# server, a Dask cluster for the solves, a process worker that runs the rank-network flow, and
# a one-shot "deploy" that registers the nightly deployment (docs/DEPLOYMENT.md).
#
#   cp .env.example .env        # then set POSTGRES_PASSWORD in .env (git ignores .env)
#   docker compose up -d --build
#
# Put the network's measurement files in ./data/network/ (profile.csv, operations.csv) or set
# TRACKDEG_NETWORK_DIR; recordings land in the "recordings" volume. Published ports listen on
# 127.0.0.1 only. Versions: the trackdeg image installs constraints.txt (make install does the
# same), whose prefect pin is the Prefect server image's tag below (tests/test_compose.py checks).
name: trackdeg

x-trackdeg-image: &trackdeg-image
  build: .
  image: trackdeg:latest

x-trackdeg-env: &trackdeg-env
  PREFECT_API_URL: http://prefect-server:4200/api
  PREFECT_SERVER_ANALYTICS_ENABLED: "false"
  DO_NOT_TRACK: "1"
  RERUN_ANALYTICS: "0"
  OPENBLAS_NUM_THREADS: "1"
  OMP_NUM_THREADS: "1"
  # the store: the password comes from .env, and reaches the flow through this variable of the
  # worker, never through a flow parameter (the deployment is registered without --db)
  TRACKDEG_DB_URL: postgresql+psycopg://trackdeg:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (cp .env.example .env)}@postgres:5432/trackdeg_store
  TRACKDEG_OUT_DIR: /recordings
  TRACKDEG_DASK_ADDRESS: tcp://dask-scheduler:8786
  # the evaluate tasks' result cache, shared by the worker and the Dask workers
  PREFECT_LOCAL_STORAGE_PATH: /cache/results

x-healthcheck-timing: &healthcheck-timing
  interval: 10s
  timeout: 5s
  retries: 12
  start_period: 30s

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: trackdeg
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (cp .env.example .env)}
      POSTGRES_DB: trackdeg
    volumes:
      - pgdata:/var/lib/postgresql/data
      - ./docker/initdb:/docker-entrypoint-initdb.d:ro
    ports:
      - "127.0.0.1:5432:5432"
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD-SHELL", "pg_isready -U trackdeg -d trackdeg"]

  prefect-server:
    image: prefecthq/prefect:3.9.8-python3.11  # = prefect in constraints.txt
    restart: unless-stopped
    command: ["prefect", "server", "start", "--host", "0.0.0.0", "--port", "4200"]
    environment:
      PREFECT_SERVER_DATABASE_CONNECTION_URL: postgresql+asyncpg://trackdeg:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (cp .env.example .env)}@postgres:5432/prefect
      PREFECT_SERVER_ANALYTICS_ENABLED: "false"
      PREFECT_UI_API_URL: http://localhost:4200/api
      DO_NOT_TRACK: "1"
    ports:
      - "127.0.0.1:4200:4200"
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:4200/api/health', timeout=4)"]

  dask-scheduler:
    <<: *trackdeg-image
    restart: unless-stopped
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    environment:
      <<: *trackdeg-env
    ports:
      - "127.0.0.1:8786:8786"
      - "127.0.0.1:8787:8787"
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8787/health', timeout=4)"]

  dask-worker:
    <<: *trackdeg-image
    restart: unless-stopped
    # one worker process with one thread per container (the solver is GIL-bound Python around
    # small numpy kernels); scale with replicas. The worker's HTTP server answers /health.
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "1", "--nthreads", "1",
              "--dashboard-address", ":8788"]
    environment:
      <<: *trackdeg-env
      # the solver's glibc malloc thresholds (trackdeg.pipeline.executors.malloc_environment)
      MALLOC_MMAP_THRESHOLD_: "33554432"
      MALLOC_TOP_PAD_: "67108864"
      MALLOC_TRIM_THRESHOLD_: "134217728"
    depends_on:
      dask-scheduler:
        condition: service_healthy
      prefect-server:
        condition: service_healthy
    deploy:
      replicas: 4
    volumes:
      - task-cache:/cache
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8788/health', timeout=4)"]

  worker:
    <<: *trackdeg-image
    restart: unless-stopped
    # polls the pool that `trackdeg deploy --pool` (service "deploy") registers the deployment for
    command: ["prefect", "worker", "start", "--pool", "trackdeg-process", "--type", "process", "--with-healthcheck"]
    working_dir: /opt/trackdeg
    environment:
      <<: *trackdeg-env
      PREFECT_HOME: /opt/trackdeg/.prefect
      PREFECT_WORKER_WEBSERVER_HOST: 127.0.0.1
      PREFECT_WORKER_WEBSERVER_PORT: "8080"
    depends_on:
      prefect-server:
        condition: service_healthy
      dask-scheduler:
        condition: service_healthy
    volumes:
      - ${TRACKDEG_NETWORK_DIR:-./data/network}:/data/network:ro
      - recordings:/recordings
      - task-cache:/cache
    healthcheck:
      <<: *healthcheck-timing
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/health', timeout=4)"]

  deploy:
    <<: *trackdeg-image
    # one-shot: registers rank-network/nightly-network-ranking (cron 0 2 * * * UTC) for the
    # worker's pool, creating the pool if missing, then exits (idempotent: safe on every `up`).
    # No --db: the flow uses the worker's TRACKDEG_DB_URL, so no password is a flow parameter.
    command: ["trackdeg", "deploy", "--pool", "trackdeg-process", "--out", "/recordings",
              "--dask", "tcp://dask-scheduler:8786", "--cron", "0 2 * * *",
              "/data/network/profile.csv", "/data/network/operations.csv"]
    restart: on-failure:5
    working_dir: /opt/trackdeg
    environment:
      <<: *trackdeg-env
    depends_on:
      prefect-server:
        condition: service_healthy
    volumes:
      - ${TRACKDEG_NETWORK_DIR:-./data/network}:/data/network:ro

volumes:
  pgdata:
  recordings:
  task-cache:
