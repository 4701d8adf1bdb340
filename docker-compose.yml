# Three services: PostgreSQL (the label store, PAWS_DATABASE_URL), the server (API, clips, pages;
# two processes on one port) and the trainer worker (clip rendering and training jobs claimed from
# the store); the server and the trainer share one data volume (datasets, clips, runs).
#   PAWS_ADMIN_TOKEN=... PAWS_DB_PASSWORD=... docker compose up
services:
  postgres:
    image: postgres:15
    command: ["postgres", "-c", "max_connections=200"]  # each server process pools up to 50
    environment:
      POSTGRES_USER: paws
      POSTGRES_DB: paws
      POSTGRES_PASSWORD: ${PAWS_DB_PASSWORD:?set PAWS_DB_PASSWORD}
    volumes:
      - paws-db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "--username", "paws", "--dbname", "paws"]
      interval: 5s
      timeout: 5s
      retries: 12
  server:
    build: .
    command: ["paws", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
    environment:
      PAWS_DATA_DIR: /data
      PAWS_DATABASE_URL: postgresql+psycopg://paws:${PAWS_DB_PASSWORD:?set PAWS_DB_PASSWORD}@postgres:5432/paws
      PAWS_ADMIN_TOKEN: ${PAWS_ADMIN_TOKEN:?set PAWS_ADMIN_TOKEN}
    ports:
      - "127.0.0.1:8000:8000"  # loopback only on the host; put a TLS proxy in front to share it
    volumes:
      - paws-data:/data
    depends_on:
      postgres:
        condition: service_healthy  # the server migrates the store when it starts
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 10s
  trainer:
    build: .
    command: ["paws", "worker"]
    environment:
      PAWS_DATA_DIR: /data
      PAWS_DATABASE_URL: postgresql+psycopg://paws:${PAWS_DB_PASSWORD:?set PAWS_DB_PASSWORD}@postgres:5432/paws
      MUJOCO_GL: egl
    volumes:
      - paws-data:/data
    depends_on:
      postgres:
        condition: service_healthy
      server:
        condition: service_healthy
volumes:
  paws-data:
  paws-db:
