#!/usr/bin/env bash
# Makes a throw-away certificate authority and one certificate per Prehend role, then writes the
# secured deployment's config files next to them, with their paths filled in:
#
#   deploy/secure/make-test-ca.sh DIR [ROUTER_HOST...]
#
# DIR gets ca.pem, one <role>.pem + <role>-key.pem per role (router, coordinator, worker,
# client), and zenohd.json5, coordinator.json5, worker.json5 and client.json5 copied from this
# folder with /etc/prehend/tls replaced by DIR. The router's certificate is valid for localhost,
# 127.0.0.1 and every ROUTER_HOST given (a DNS name or an IP address); clients check it against
# the name in their connect endpoint.
#
# The role is the certificate's common name (prehend-coordinator, prehend-worker,
# prehend-client): the router's access-control rules (zenohd.json5) grant each common name its
# role's keys. Test use only: the CA key sits unprotected in DIR. For production, issue the same
# common names from your own CA (docs/security.md).
set -euo pipefail

if [ $# -lt 1 ]; then
    echo "usage: $0 DIR [ROUTER_HOST...]" >&2
    exit 2
fi
command -v openssl >/dev/null || { echo "$0: openssl is needed (apt-get install openssl)" >&2; exit 1; }

here="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$1"
dir="$(cd "$1" && pwd)"
shift
days=825

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
    if [[ "$host" =~ ^[0-9.]+$ || "$host" == *:* ]]; then san="$san,IP:$host"; else san="$san,DNS:$host"; fi
done

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

key "$dir/ca-key.pem"
openssl req -x509 -new -key "$dir/ca-key.pem" -days "$days" -subj "/CN=prehend-test-ca" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$dir/ca.pem" 2>/dev/null

# role, extra subjectAltName entries
issue() {
    local role=$1 alt=$2
    key "$dir/$role-key.pem"
    openssl req -new -key "$dir/$role-key.pem" -subj "/CN=prehend-$role" -out "$dir/$role.csr" 2>/dev/null
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature,keyEncipherment"
        echo "extendedKeyUsage=serverAuth,clientAuth"
        echo "subjectAltName=$alt"
    } >"$dir/$role.ext"
    openssl x509 -req -in "$dir/$role.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca-key.pem" \
        -CAcreateserial -days "$days" -extfile "$dir/$role.ext" -out "$dir/$role.pem" 2>/dev/null
    rm -f "$dir/$role.csr" "$dir/$role.ext"
}

issue router "$san"
for role in coordinator worker client; do
    issue "$role" "DNS:prehend-$role"
done
rm -f "$dir/ca.srl"
chmod 600 "$dir"/*-key.pem

for f in zenohd coordinator worker client; do
    sed "s#/etc/prehend/tls#$dir#g" "$here/$f.json5" >"$dir/$f.json5"
done
echo "$dir: ca.pem, router/coordinator/worker/client certificates and json5 configs" >&2
