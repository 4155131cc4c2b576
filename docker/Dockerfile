# frischd (and the frisch CLI) in one image.
#
# Build from the repository root:
#     docker build -f docker/Dockerfile -t frisch:latest .
# Run one daemon against a zenoh router (the router keeps zenohd's 7447; frischd's own
# default listen port is 7450, so both can share a host):
#     docker run --rm frisch:latest --mode client --no-listen --connect tcp/router:7447
#
# The same flags are run by tests/e2e/test_shard.py (taken from docker/compose.yaml).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
COPY pyproject.toml README.md ./
COPY src ./src
COPY wire ./wire
COPY estimators ./estimators
COPY service ./service
COPY clients ./clients
RUN pip install . \
    && useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin frisch \
    && mkdir -p /data && chown frisch /data

# snapshots live here; mount a volume so they survive the container
VOLUME /data
USER frisch
# 7450: zenoh (only when listening, e.g. --mode peer --listen tcp/0.0.0.0:7450)
# 9464: Prometheus metrics (--metrics 0.0.0.0:9464, or [::]:9464 for IPv6)
EXPOSE 7450 9464

# healthy = the metrics endpoint answers (the daemon's threads are up)
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9464/metrics', timeout=2)"]

ENTRYPOINT ["frischd"]
CMD ["--mode", "client", "--no-listen", "--connect", "tcp/router:7447", \
     "--snapshot", "/data/frischd.snapshot", "--snapshot-interval", "30", \
     "--metrics", "0.0.0.0:9464"]
