# hybridmap on Debian 12, built with the same scripts the tests use.
#   docker build -f docker/Dockerfile -t hybridmap .
# The server listens beyond loopback, so it needs TLS and an admin token (docs/security.md):
# mount them at /certs (docker/make-certs.sh makes a private CA, a server certificate and a token).
FROM debian:12
WORKDIR /src/hybridmap
COPY . .
RUN bash scripts/setup && cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DHYBRIDMAP_BUILD_TESTS=OFF -DHYBRIDMAP_BUILD_BENCH=OFF \
 && cmake --build build -j"$(nproc)" \
 && install -m 755 build/server/hybridmapd build/cli/hybridmap docker/make-certs.sh /usr/local/bin/
VOLUME /data
EXPOSE 50051
CMD ["hybridmapd", "--listen", "0.0.0.0:50051", "--db", "/data/hybridmap.sqlite", \
     "--tls-cert", "/certs/server.pem", "--tls-key", "/certs/server.key", \
     "--admin-token-file", "/certs/admin-token"]
