# The stack on one host: Redis (AOF on a volume; maxmemory + volatile-lru evicts only the SDF cache's keys, which
# carry a TTL, never the queue or the job records), the API and the workers sharing one data volume.
# Build the image yourself (there is no published one):  docker compose build
# Scale the workers on this host:                        docker compose up --scale worker=4
# Workers on other hosts: run the same image's `reachgrasp worker` with the same REDIS_URL and the data volume
# mounted at /data (README, "Workers on Redis").
name: reachgrasp

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec", "--save", "",
              "--maxmemory", "2gb", "--maxmemory-policy", "volatile-lru"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api:
    build:
      context: .
      dockerfile: docker/Dockerfile
    image: reachgrasp:latest
    command: ["reachgrasp", "serve"]
    environment:
      REDIS_URL: redis://redis:6379/0
      REACHGRASP_DATA_DIR: /data
      REACHGRASP_HOST: 0.0.0.0
      REACHGRASP_PORT: "8000"
    ports:
      - "8000:8000"
    volumes:
      - reachgrasp-data:/data
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/healthz"]
      interval: 10s
      timeout: 3s
      start_period: 60s
      retries: 3
    restart: unless-stopped

  worker:
    image: reachgrasp:latest
    command: ["reachgrasp", "worker", "--processes", "1"]
    environment:
      REDIS_URL: redis://redis:6379/0
      REACHGRASP_DATA_DIR: /data
    volumes:
      - reachgrasp-data:/data
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      # healthy while this container's worker heartbeat key is in Redis (written every second, 3 s TTL)
      test: ["CMD", "python", "-c", "import os, socket, redis; r = redis.Redis.from_url(os.environ['REDIS_URL']); raise SystemExit(0 if r.keys('rg:worker:' + socket.gethostname() + ':*') else 1)"]
      interval: 15s
      timeout: 5s
      start_period: 120s
      retries: 3
    restart: unless-stopped

volumes:
  redis-data:
  reachgrasp-data:
