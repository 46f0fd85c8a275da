# slam-service: the HTTP service on SQLite (or PostgreSQL through SLAM_DB), for the official python:3.11-slim.
# Build:  docker build --network=host -t slam-service .
# Run:    see "Running in a container" in docs/deployment.md.

# Build stage: install the package and its dependencies into a virtual
# environment, so the runtime stage gets them without pip caches or sources.
FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
# scikit-sparse (the SE(2) solver's CHOLMOD) compiles against SuiteSparse
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      gcc libc6-dev python3-dev libsuitesparse-dev \
 && rm -rf /var/lib/apt/lists/*
RUN python -m venv /opt/venv
WORKDIR /src
COPY . .
RUN /opt/venv/bin/python -m pip install .

FROM python:3.11-slim
# CHOLMOD's shared library, which scikit-sparse loads
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends libcholmod3 \
 && rm -rf /var/lib/apt/lists/*
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    SLAM_HOST=0.0.0.0 \
    SLAM_PORT=8000 \
    SLAM_DB=/data/slam.db
# A fixed uid, so that a host directory mounted at /data can be given to it.
RUN groupadd --gid 10001 slam \
 && useradd --uid 10001 --gid slam --no-create-home --home-dir /nonexistent --shell /usr/sbin/nologin slam \
 && mkdir /data && chown slam:slam /data
COPY --from=build /opt/venv /opt/venv
# A named volume is first filled from here, so it starts owned by slam.
VOLUME /data
USER slam
EXPOSE 8000
# slim has no curl: ask /healthz with Python, on loopback and the port the
# service uses (it listens on 0.0.0.0 or 127.0.0.1).
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('SLAM_PORT', '8000'), timeout=2)"]
ENTRYPOINT ["slam-service"]
