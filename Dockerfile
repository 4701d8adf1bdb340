# One image for both services: `server` (FastAPI, no simulator imports) and `trainer` (the worker
# that renders clips and trains). Off-screen rendering uses EGL (Mesa's llvmpipe without a GPU).
#
# torch comes from TORCH_INDEX, by default PyTorch's CPU-only wheels (no CUDA libraries in the
# image). For a GPU trainer, build with PyPI's default Linux build of torch, which bundles CUDA:
#   docker build --build-arg TORCH_INDEX=https://pypi.org/simple -t paws-studio:cuda .
FROM python:3.11-slim-bookworm
RUN apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri libosmesa6 \
    && rm -rf /var/lib/apt/lists/*
ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
RUN pip install --no-cache-dir --index-url "$TORCH_INDEX" "torch==$TORCH_VERSION"
WORKDIR /src
COPY pyproject.toml README.md LICENSE ./
COPY storage storage
COPY trainer trainer
COPY server server
COPY cli cli
COPY web web
# the package as its wheel installs it: web pages, shipped checkpoints and migrations as package data
RUN pip install --no-cache-dir . && rm -rf /src/build
WORKDIR /app
ENV PAWS_DATA_DIR=/data MUJOCO_GL=egl
VOLUME /data
CMD ["paws", "--help"]
