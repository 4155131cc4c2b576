# Frisch on one zenoh network: a zenoh router, two daemon shards, a load generator.
#
#     docker compose -f docker/compose.yaml up --build
#     docker compose -f docker/compose.yaml run --rm cli status
#     curl -s localhost:9464/metrics            # shard-a; shard-b on 9465
#
# shard-a owns every session under plant-a/, shard-b every one under plant-b/;
# a create for any other name is refused (not_owned). For an active-active
# replica of shard-a, copy its service with another --id and the same --owns.
# Commands are JSON-style lists so tests/e2e/test_shard.py can run exactly these.
# The router listens on zenohd's default 7447; the shards are its clients and do not
# listen (a frischd that listens defaults to 7450, so it never clashes with a router).
name: frisch

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--rest-http-port", "none"]
    ports:
      - "7447:7447"
    restart: unless-stopped

  shard-a:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: frisch:latest
    command: ["--id", "shard-a", "--mode", "client", "--no-listen", "--connect", "tcp/router:7447", "--owns", "plant-a/**", "--snapshot", "/data/shard-a.snapshot", "--snapshot-interval", "30", "--metrics", "0.0.0.0:9464"]
    volumes:
      - shard-a-data:/data
    ports:
      - "9464:9464"
    depends_on:
      - router
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped

  shard-b:
    image: frisch:latest
    command: ["--id", "shard-b", "--mode", "client", "--no-listen", "--connect", "tcp/router:7447", "--owns", "plant-b/**", "--snapshot", "/data/shard-b.snapshot", "--snapshot-interval", "30", "--metrics", "0.0.0.0:9464"]
    volumes:
      - shard-b-data:/data
    ports:
      - "9465:9464"
    depends_on:
      - router
      - shard-a
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped

  loadgen:
    image: frisch:latest
    entrypoint: ["frisch"]
    command: ["loadgen", "--connect", "tcp/router:7447", "--kind", "bbrf", "--sessions", "20", "--name-prefix", "plant-a/load", "--rows", "10", "--rate", "2000", "--duration", "60", "--query-rate", "20", "--watchers", "1"]
    depends_on:
      - shard-a
      - shard-b

  cli:
    image: frisch:latest
    entrypoint: ["frisch"]
    command: ["status", "--connect", "tcp/router:7447"]
    profiles:
      - tools
    depends_on:
      - router

volumes:
  shard-a-data: {}
  shard-b-data: {}
