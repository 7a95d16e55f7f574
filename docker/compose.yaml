# hybridmapd plus one simulated robot streaming a stop-and-scan run into it, over TLS with tokens.
#   docker compose -f docker/compose.yaml up
# `certs` makes a private CA, the server's certificate and an admin token once (volume certs);
# the robot gets a robot token of its own from the admin token and uploads with it.
services:
  certs:
    build: { context: .., dockerfile: docker/Dockerfile }
    command: ["make-certs.sh", "/certs", "localhost", "server"]
    volumes: ["certs:/certs"]
  server:
    build: { context: .., dockerfile: docker/Dockerfile }
    depends_on: { certs: { condition: service_completed_successfully } }
    volumes: ["map-data:/data", "certs:/certs:ro"]
    ports: ["50051:50051"]
  robot:
    build: { context: .., dockerfile: docker/Dockerfile }
    depends_on: [server]
    volumes: ["certs:/certs:ro"]
    environment: { HYBRIDMAP_SERVER: "server:50051", HYBRIDMAP_TLS_CA: /certs/ca.pem }
    command: ["sh", "-c", "sleep 2; admin=$$(cat /certs/admin-token); hybridmap map create lab --token $$admin || true; HYBRIDMAP_TOKEN=$$(hybridmap admin token create --role robot --robot sim_robot_1 --maps lab --token $$admin) hybridmap simulate --server server:50051 --map lab --robots 1 --sensor lms200"]
volumes:
  map-data: {}
  certs: {}
