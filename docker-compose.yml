# trackdeg as a service: PostgreSQL (Prefect's database and the hotspot store), a Prefect
# server, a process worker that runs the rank-network flow, and a Dask cluster for the solves.
# See docs/DEPLOYMENT.md. Put the network's measurement files in ./data/network/
# (profile.csv, operations.csv) or set TRACKDEG_NETWORK_DIR; recordings land in the
# "recordings" volume.
name: trackdeg

x-trackdeg-env: &trackdeg-env
  PREFECT_API_URL: http://prefect-server:4200/api
  PREFECT_SERVER_ANALYTICS_ENABLED: "false"
  DO_NOT_TRACK: "1"
  RERUN_ANALYTICS: "0"
  OPENBLAS_NUM_THREADS: "1"
  OMP_NUM_THREADS: "1"
  TRACKDEG_DB_URL: postgresql+psycopg://trackdeg:${POSTGRES_PASSWORD:-trackdeg}@postgres:5432/trackdeg_store
  TRACKDEG_OUT_DIR: /recordings
  TRACKDEG_DASK_ADDRESS: tcp://dask-scheduler:8786
  # the evaluate tasks' result cache, shared by the worker and the Dask workers
  PREFECT_LOCAL_STORAGE_PATH: /cache/results

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: trackdeg
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-trackdeg}
      POSTGRES_DB: trackdeg
    volumes:
      - pgdata:/var/lib/postgresql/data
      - ./docker/initdb:/docker-entrypoint-initdb.d:ro
    ports:
      - "5432:5432"
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U trackdeg -d trackdeg"]
      interval: 5s
      timeout: 5s
      retries: 10

  prefect-server:
    image: prefecthq/prefect:3.9.8-python3.11  # = prefect in constraints.txt
    command: ["prefect", "server", "start", "--host", "0.0.0.0", "--port", "4200"]
    environment:
      PREFECT_API_DATABASE_CONNECTION_URL: postgresql+asyncpg://trackdeg:${POSTGRES_PASSWORD:-trackdeg}@postgres:5432/prefect
      PREFECT_SERVER_ANALYTICS_ENABLED: "false"
      PREFECT_UI_API_URL: http://localhost:4200/api
      DO_NOT_TRACK: "1"
    ports:
      - "4200:4200"
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://localhost:4200/api/health')"]
      interval: 10s
      timeout: 5s
      retries: 12

  dask-scheduler:
    build: .
    image: trackdeg:latest
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    environment:
      <<: *trackdeg-env
    ports:
      - "8786:8786"
      - "8787:8787"

  dask-worker:
    image: trackdeg:latest
    # one thread per worker process: the solver is GIL-bound Python + small numpy kernels
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "2", "--nthreads", "1"]
    environment:
      <<: *trackdeg-env
      # the solver's glibc malloc thresholds (trackdeg.pipeline.executors.malloc_environment)
      MALLOC_MMAP_THRESHOLD_: "33554432"
      MALLOC_TOP_PAD_: "67108864"
      MALLOC_TRIM_THRESHOLD_: "134217728"
    depends_on:
      - dask-scheduler
      - prefect-server
    deploy:
      replicas: 2
    volumes:
      - ${TRACKDEG_NETWORK_DIR:-./data/network}:/data/network:ro
      - recordings:/recordings
      - task-cache:/cache

  worker:
    image: trackdeg:latest
    command: ["prefect", "worker", "start", "--pool", "trackdeg-process", "--type", "process"]
    working_dir: /opt/trackdeg
    environment:
      <<: *trackdeg-env
      PREFECT_HOME: /opt/trackdeg/.prefect
    depends_on:
      prefect-server:
        condition: service_healthy
      dask-scheduler:
        condition: service_started
    volumes:
      - ${TRACKDEG_NETWORK_DIR:-./data/network}:/data/network:ro
      - recordings:/recordings
      - task-cache:/cache

  deploy:
    image: trackdeg:latest
    # registers the nightly deployment (cron 0 2 * * *) for the worker's pool, then exits
    command: ["python", "flows/deploy.py", "deploy", "--pool", "trackdeg-process"]
    working_dir: /opt/trackdeg
    environment:
      <<: *trackdeg-env
    depends_on:
      prefect-server:
        condition: service_healthy
    restart: on-failure

volumes:
  pgdata:
  recordings:
  task-cache:
