# The service scaled out: API replicas behind nginx, Redis for the shared cache and job state,
# and a Dask cluster (scheduler + workers) for the blocks of large meshes.
#
#   docker compose up -d --build                        # http://localhost:8000 (nginx)
#   API_REPLICAS=4 DASK_WORKERS=6 docker compose up -d  # or: docker compose up -d --scale api=4
#   docker compose restart nginx                        # after scaling api: nginx resolves it at start
#
# Every SDF_* setting of the API is listed under x-api-env with its default (see README
# "Settings"); override any of them from the shell or an .env file beside this file.

name: sdf

x-image: &image
  image: sdf-service:${SDF_TAG:-latest}
  build: .
  restart: unless-stopped
  init: true
  stop_grace_period: 15s

x-api-env: &api-env
  # wiring: replicas share results and jobs through Redis; large meshes go to the Dask cluster
  SDF_REDIS_URL: redis://redis:6379/0
  SDF_DASK_SCHEDULER: tcp://scheduler:8786
  SDF_DASK_MIN_RESOLUTION: ${SDF_DASK_MIN_RESOLUTION:-384}
  # limits (the API answers 413 above them)
  SDF_MAX_RESOLUTION: ${SDF_MAX_RESOLUTION:-1024}
  SDF_MAX_NODES: ${SDF_MAX_NODES:-10000}
  SDF_MAX_DEPTH: ${SDF_MAX_DEPTH:-128}
  SDF_MAX_POINTS: ${SDF_MAX_POINTS:-100000}
  SDF_MAX_BODY_BYTES: ${SDF_MAX_BODY_BYTES:-8388608}
  SDF_BODY_TIMEOUT_S: ${SDF_BODY_TIMEOUT_S:-30}
  SDF_MAX_CONNECTIONS: ${SDF_MAX_CONNECTIONS:-1024}
  SDF_REQUEST_TIMEOUT_S: ${SDF_REQUEST_TIMEOUT_S:-60}
  SDF_JOB_TIMEOUT_S: ${SDF_JOB_TIMEOUT_S:-600}
  SDF_MAX_SMOOTH_ITERATIONS: ${SDF_MAX_SMOOTH_ITERATIONS:-100}
  SDF_MAX_IMAGE_SIZE: ${SDF_MAX_IMAGE_SIZE:-2048}
  SDF_MAX_ASSET_BYTES: ${SDF_MAX_ASSET_BYTES:-67108864}
  SDF_MAX_ASSET_TRIANGLES: ${SDF_MAX_ASSET_TRIANGLES:-2000000}
  # each replica's process pool (keep SDF_WORKERS at or below the replica's CPU limit)
  SDF_WORKERS: ${SDF_WORKERS:-2}
  SDF_QUEUE: ${SDF_QUEUE:-16}
  SDF_MAX_JOBS: ${SDF_MAX_JOBS:-64}
  # fair sharing: one client (API key, else address) holds at most this share of workers, queue and jobs;
  # jobs together at most SDF_JOB_SHARE of the workers; a request waits SDF_QUEUE_WAIT_S at most (then 503)
  SDF_CLIENT_SHARE: ${SDF_CLIENT_SHARE:-0.5}
  SDF_JOB_SHARE: ${SDF_JOB_SHARE:-0.5}
  # shares bind only under contention: idle workers are lent past a share and taken back at once
  SDF_LEND_IDLE: ${SDF_LEND_IDLE:-true}
  SDF_QUEUE_WAIT_S: ${SDF_QUEUE_WAIT_S:-10}
  # each worker's memory ceiling (empty: the container's memory / (2 × SDF_WORKERS)); jobs' results in memory
  SDF_WORKER_MEMORY_BYTES: ${SDF_WORKER_MEMORY_BYTES:-}
  SDF_JOB_RESULT_BYTES: ${SDF_JOB_RESULT_BYTES:-536870912}
  # results
  SDF_CACHE_BYTES: ${SDF_CACHE_BYTES:-268435456}
  # checked mesh plans by the bytes of their bodies (a repeated request skips parsing)
  SDF_PLAN_MEMO_BYTES: ${SDF_PLAN_MEMO_BYTES:-33554432}
  SDF_CACHE_TTL_S: ${SDF_CACHE_TTL_S:-86400}
  SDF_JOB_TTL_S: ${SDF_JOB_TTL_S:-3600}
  SDF_JOB_HEARTBEAT_S: ${SDF_JOB_HEARTBEAT_S:-5}
  # each Redis call gives up after this; then Redis rests 5 s (circuit breaker): meshes miss, jobs 503
  SDF_REDIS_TIMEOUT_S: ${SDF_REDIS_TIMEOUT_S:-1}
  # uploaded meshes (POST /v1/assets): kept in Redis this long; each replica caches the ones it reads
  SDF_ASSET_TTL_S: ${SDF_ASSET_TTL_S:-604800}
  SDF_ASSET_MEMORY_BYTES: ${SDF_ASSET_MEMORY_BYTES:-536870912}
  # access
  SDF_CORS_ORIGINS: ${SDF_CORS_ORIGINS:-}
  SDF_API_KEY: ${SDF_API_KEY:-}
  SDF_AUTH_FAILURES: ${SDF_AUTH_FAILURES:-20}
  # nginx is the only peer of the api on the compose network: its X-Forwarded-For names the client
  SDF_TRUSTED_PROXIES: ${SDF_TRUSTED_PROXIES:-10.0.0.0/8,172.16.0.0/12,192.168.0.0/16}
  SDF_LOG_LEVEL: ${SDF_LOG_LEVEL:-info}
  # the playground at GET /
  SDF_PLAYGROUND_JOB_RESOLUTION: ${SDF_PLAYGROUND_JOB_RESOLUTION:-160}

services:
  nginx:
    image: nginx:1.27-alpine
    restart: unless-stopped
    ports:
      - "${SDF_PORT:-8000}:80"
    volumes:
      - ./service/deploy/nginx.conf:/etc/nginx/nginx.conf:ro
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1/nginx-health"]
      interval: 10s
      timeout: 3s
      retries: 3
    deploy:
      resources:
        limits:
          cpus: "1"
          memory: 256M

  api:
    <<: *image
    command: ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]
    environment: *api-env
    expose:
      - "8000"
    depends_on:
      redis:
        condition: service_healthy
      scheduler:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
      interval: 15s
      timeout: 5s
      start_period: 30s
      retries: 3
    deploy:
      replicas: ${API_REPLICAS:-3}
      resources:
        limits:
          cpus: "${API_CPUS:-2}"
          memory: ${API_MEMORY:-4G}

  redis:
    image: redis:7-alpine
    restart: unless-stopped
    # a cache and short-lived job state: no persistence; every key has a TTL, evict the oldest
    command: ["redis-server", "--save", "", "--appendonly", "no",
              "--maxmemory", "${REDIS_MAXMEMORY:-1gb}", "--maxmemory-policy", "volatile-lru"]
    expose:
      - "6379"
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 10s
      timeout: 3s
      retries: 3
    deploy:
      resources:
        limits:
          cpus: "1"
          memory: ${REDIS_MEMORY:-1280M}

  scheduler:
    <<: *image
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787"]
    expose:
      - "8786"
      - "8787"
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8787/health', timeout=4)"]
      interval: 15s
      timeout: 5s
      start_period: 20s
      retries: 3
    deploy:
      resources:
        limits:
          cpus: "1"
          memory: 1G

  worker:
    <<: *image
    # each worker runs region tasks of the sparse mesher (one per thread); memory limit: the container's
    command: ["dask", "worker", "tcp://scheduler:8786", "--nthreads", "${DASK_WORKER_THREADS:-2}",
              "--nworkers", "1", "--dashboard-address", ":8788"]
    depends_on:
      scheduler:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8788/health', timeout=4)"]
      interval: 15s
      timeout: 5s
      start_period: 20s
      retries: 3
    deploy:
      replicas: ${DASK_WORKERS:-2}
      resources:
        limits:
          cpus: "${DASK_WORKER_CPUS:-2}"
          memory: ${DASK_WORKER_MEMORY:-4G}
