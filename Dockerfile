# trackdeg with Prefect, prefect-dask and Dask: the image of the docker-compose worker,
# dask-scheduler and dask-worker services (they must all run the same trackdeg code).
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
# the same pinned versions as `make install` (constraints.txt); the schemas ship inside the package
RUN pip install --upgrade pip && pip install -c constraints.txt '.[service]'
CMD ["trackdeg", "--help"]
