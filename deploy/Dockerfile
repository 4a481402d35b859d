# somtrack service image: small (python:3.11-slim, no compilers in the final stage), non-root.
#
#   docker build -f deploy/Dockerfile -t somtrack .          (from the repository root)
#   docker run --rm -p 5000:5000/udp -p 8765:8765 somtrack   (DTrack UDP in, viewer/ws/metrics out)
#
# DTrack sends UDP to port 5000 (set "output net ... udp <host> 5000" on the controller): the UDP
# port has to be published explicitly (`-p 5000:5000/udp`); a plain `-p 5000:5000` is TCP only.
# Multicast DTrack output (SOMTRACK_MULTICAST=239.x.y.z) does not cross Docker's bridge network:
# run the container with `--network host` (compose: `network_mode: host`, then no `ports:`).

# -- three.js for the viewer, from the npm registry (the same lock as `make`) -------------------
FROM node:20-slim AS viewer
WORKDIR /src
COPY package.json package-lock.json ./
RUN npm ci --no-audit --no-fund --loglevel=error \
 && mkdir -p vendor/addons/controls \
 && cp node_modules/three/build/three.module.js node_modules/three/build/three.core.js vendor/ \
 && cp node_modules/three/examples/jsm/controls/OrbitControls.js vendor/addons/controls/ \
 && cp node_modules/three/LICENSE vendor/THREE-LICENSE

# -- Python dependencies from the hash-pinned lock, into a venv we copy as a whole -------------
FROM python:3.11-slim AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python -m venv /opt/somtrack
COPY requirements.lock /tmp/requirements.lock
RUN /opt/somtrack/bin/pip install --require-hashes -r /tmp/requirements.lock \
 && /opt/somtrack/bin/pip uninstall -y pytest pytest-asyncio pytest-timeout hypothesis ruff mypy \
      coverage playwright atheris
COPY pyproject.toml README.md /src/
COPY protocol /src/protocol
COPY replay /src/replay
COPY service /src/service
COPY --from=viewer /src/vendor /src/service/viewer/vendor
RUN /opt/somtrack/bin/pip install --no-deps --no-build-isolation /src

# -- runtime ------------------------------------------------------------------------------------
FROM python:3.11-slim
COPY --from=build /opt/somtrack /opt/somtrack
RUN useradd --system --uid 10001 --home-dir /var/lib/somtrack --create-home somtrack
USER 10001:10001
WORKDIR /var/lib/somtrack
ENV PATH=/opt/somtrack/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    SOMTRACK_UDP=0.0.0.0:5000 \
    SOMTRACK_HTTP=0.0.0.0:8765
# DTrack data (UDP) and HTTP: viewer /, stream /ws, /healthz, /metrics
EXPOSE 5000/udp 8765/tcp
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
  CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8765/healthz', timeout=2).status != 200)"]
ENTRYPOINT ["somtrack"]
CMD ["serve"]
