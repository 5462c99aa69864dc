#!/usr/bin/env bash
# Certificates for a multi-host fleet (mutual TLS on Zenoh): a CA, the router's certificate and
# one client certificate per identity, its common name being the identity the router's access
# control knows (gcs, sitl, bridge-<id>, or a group name from `gcs secure-configs --group`).
#
#   deploy/tls/make-certs.sh OUT_DIR ROUTER_SAN NAME...
#   deploy/tls/make-certs.sh /etc/covernet/tls "DNS:ground.local,IP:10.0.0.1" gcs sitl bridges:1-57
#
# ROUTER_SAN: every name or address clients dial the router by (openssl subjectAltName syntax).
# NAME: an identity, or bridges:A-B for bridge-A ... bridge-B. Keys are P-256, valid 2 years;
# an existing CA in OUT_DIR is reused, so more identities can be added later. Keep ca.key off
# the vehicles: each host needs ca.pem and its own <name>.pem and <name>.key only.
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
out=$1 san=$2
shift 2
mkdir -p "$out"
umask 077
days=730
if [ ! -f "$out/ca.pem" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
    -keyout "$out/ca.key" -out "$out/ca.pem" -subj "/CN=covernet fleet CA" 2>/dev/null
fi
issue() { # name subjectAltName
  local name=$1 alt=$2 ext
  ext=$(mktemp)
  printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' "$alt" >"$ext"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout "$out/$name.key" \
    -out "$out/$name.csr" -subj "/CN=$name" 2>/dev/null
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
    -days "$days" -out "$out/$name.pem" -extfile "$ext" 2>/dev/null
  rm -f "$out/$name.csr" "$ext"
}
issue router "$san"
count=1
for name in "$@"; do
  if [[ $name =~ ^bridges:([0-9]+)-([0-9]+)$ ]]; then
    for id in $(seq "${BASH_REMATCH[1]}" "${BASH_REMATCH[2]}"); do
      issue "bridge-$id" "DNS:bridge-$id"
      count=$((count + 1))
    done
  else
    issue "$name" "DNS:$name"
    count=$((count + 1))
  fi
done
chmod 644 "$out"/*.pem
echo "$count certificates signed by $out/ca.pem -> $out" >&2
