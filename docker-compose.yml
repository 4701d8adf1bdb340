# Two services over one data volume: the server (API, clips, pages) and the trainer worker
# (clip rendering and training jobs claimed from the store).
#   PAWS_ADMIN_TOKEN=... docker compose up
services:
  server:
    build: .
    command: ["paws", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      PAWS_DATA_DIR: /data
      PAWS_ADMIN_TOKEN: ${PAWS_ADMIN_TOKEN:?set PAWS_ADMIN_TOKEN}
    ports:
      - "127.0.0.1:8000:8000"  # loopback only on the host; put a TLS proxy in front to share it
    volumes:
      - paws-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 10s
  trainer:
    build: .
    command: ["paws", "worker"]
    environment:
      PAWS_DATA_DIR: /data
      MUJOCO_GL: egl
    volumes:
      - paws-data:/data
    depends_on:
      - server
volumes:
  paws-data:
