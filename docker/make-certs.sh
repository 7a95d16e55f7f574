#!/usr/bin/env sh
# Makes what a hybridmapd beyond loopback needs into DIR (default /certs), once: a private CA
# (ca.pem, ca.key), a server certificate for the names given (server.pem, server.key; default
# "localhost server"), and a random admin token (admin-token). Existing files are kept.
#   docker/make-certs.sh /certs server.example.org
set -eu
dir="${1:-/certs}"
shift 2>/dev/null || true
names="${*:-localhost server}"
mkdir -p "$dir"
cd "$dir"
umask 077
[ -f admin-token ] || openssl rand -hex 32 > admin-token
if [ ! -f ca.pem ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout ca.key \
    -out ca.pem -days 3650 -subj /CN=hybridmap-ca 2>/dev/null
fi
if [ ! -f server.pem ]; then
  san="IP:127.0.0.1"
  for n in $names; do san="$san,DNS:$n"; done
  printf "subjectAltName=%s\n" "$san" > san.ext
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout server.key \
    -out server.csr -subj /CN=hybridmapd 2>/dev/null
  openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out server.pem \
    -days 825 -extfile san.ext 2>/dev/null
  rm -f server.csr san.ext
fi
chmod 644 ca.pem server.pem
echo "make-certs: $dir has ca.pem, server.pem/.key (for: $names) and admin-token"
