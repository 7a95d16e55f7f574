# hybridmapd plus one simulated robot streaming a stop-and-scan run into it.
#   docker compose -f docker/compose.yaml up
services:
  server:
    build: { context: .., dockerfile: docker/Dockerfile }
    command: ["hybridmapd", "--listen", "0.0.0.0:50051", "--db", "/data/hybridmap.sqlite"]
    volumes: ["map-data:/data"]
    ports: ["50051:50051"]
  robot:
    build: { context: .., dockerfile: docker/Dockerfile }
    depends_on: [server]
    command: ["sh", "-c", "hybridmap map create --server server:50051 lab || true; hybridmap simulate --server server:50051 --map lab --robots 1 --sensor lms200"]
volumes:
  map-data: {}
