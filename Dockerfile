# trackdeg with Prefect, prefect-dask and Dask: the image of the docker-compose worker, deploy,
# dask-scheduler and dask-worker services (they must all run the same trackdeg code). The build
# context is filtered by .dockerignore (no .venv, .git, data or results).
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    OPENBLAS_NUM_THREADS=1 \
    OMP_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 \
    PREFECT_SERVER_ANALYTICS_ENABLED=false \
    DO_NOT_TRACK=1 \
    RERUN_ANALYTICS=0
WORKDIR /opt/trackdeg
COPY pyproject.toml README.md constraints.txt ./
COPY src ./src
COPY flows ./flows
# the same pinned versions as `make install` (constraints.txt: prefect there = the compose Prefect
# server image's tag); the schemas ship inside the package; `pip check`: the pins co-install
RUN pip install --upgrade pip && pip install -c constraints.txt '.[service]' && pip check
# the mount points of docker-compose's volumes (measurements, recordings, the evaluate cache)
RUN mkdir -p /data/network /recordings /cache/results
CMD ["trackdeg", "--help"]
