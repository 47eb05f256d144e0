# The sdf service image: the API (`python -m service`), and the Dask scheduler and workers of
# docker-compose.yml (`dask scheduler`, `dask worker`: the workers import the same `sdf`).
# Build: docker build -t sdf-service .   Run: docker run -p 8000:8000 sdf-service
#
# The project is installed in place (editable) under /app: the service reads the committed
# openapi/ folder beside its package, and every process of the image imports the same code.

FROM python:3.11-slim-bookworm AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PIP_ROOT_USER_ACTION=ignore
# g++: meshoptimizer's Python binding (compressed glTF) is published as source only; the compiler
# stays in this build stage, not in the image.
# hadolint ignore=DL3008
RUN apt-get update && apt-get install -y --no-install-recommends g++ \
    && rm -rf /var/lib/apt/lists/*
RUN python -m venv /opt/venv
WORKDIR /app
COPY pyproject.toml README.md ./
COPY sdf ./sdf
COPY service ./service
COPY openapi ./openapi
RUN /opt/venv/bin/pip install -e ".[dask,meshlab]"
# The compiled kernels (sdf/jit.py), compiled once here into a seed cache: the image's root may be
# read-only, so at run time numba's cache lives in the temp dir, filled from this seed on start.
# A generic CPU target keeps the seed valid on whatever x86-64 host runs the image.
ENV NUMBA_CPU_NAME=generic
RUN NUMBA_CACHE_DIR=/app/.jit-seed /opt/venv/bin/python -m sdf warm

FROM python:3.11-slim-bookworm
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 \
    NUMBA_CPU_NAME=generic SDF_JIT_SEED=/app/.jit-seed
# libosmesa6: the offscreen OpenGL that VTK loads for POST /v1/render (a container has no display).
# Unpinned on purpose: Debian's security updates of the GL stack matter more than byte-equal images.
# hadolint ignore=DL3008
RUN apt-get update && apt-get install -y --no-install-recommends libosmesa6 \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --system --uid 10001 --create-home --shell /usr/sbin/nologin sdf
COPY --from=build /opt/venv /opt/venv
COPY --from=build /app /app
WORKDIR /app
USER 10001
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
CMD ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]
