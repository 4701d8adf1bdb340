# One image for both services: `server` (FastAPI, no simulator imports) and `trainer` (the worker
# that renders clips and trains). Off-screen rendering uses EGL (Mesa's llvmpipe without a GPU).
FROM python:3.11-slim-bookworm
RUN apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri libosmesa6 git \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY storage storage
COPY trainer trainer
COPY server server
COPY web web
# PIP_EXTRA_INDEX_URL (a build argument) can point pip at a CPU-only torch wheel index.
ARG PIP_EXTRA_INDEX_URL=""
RUN pip install --no-cache-dir "torch==2.13.0" && pip install --no-cache-dir -e .
ENV PAWS_DATA_DIR=/data MUJOCO_GL=egl
VOLUME /data
CMD ["paws", "--help"]
