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
umask 077

if [ $# -lt 1 ]; then
    echo "usage: $0 DIR [ROUTER_HOST...]" >&2
    exit 2
fi
command -v openssl >/dev/null || { echo "$0: openssl is needed (apt-get install openssl)" >&2; exit 1; }

here="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$1"
dir="$(cd "$1" && pwd)"
shift
if [ -e "$dir/ca-key.pem" ]; then
    echo "$0: $dir already holds a CA; remove it or choose another DIR" >&2
    exit 1
fi
days=825

san="DNS:localhost,IP:127.0.0.1"
for host in "$@"; do
    if [[ "$host" =~ ^[0-9]{1,3}(\.[0-9]{1,3}){3}$ || "$host" =~ ^[0-9a-fA-F:]*:[0-9a-fA-F:]*$ ]]; then
        san="$san,IP:$host"
    elif [[ "$host" =~ ^[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?$ ]]; then
        san="$san,DNS:$host"
    else
        echo "$0: '$host' is neither a host name nor an IP address (give it without a port)" >&2
        exit 2
    fi
done

# openssl, quiet unless it fails.
ossl() {
    local out
    if ! out="$(openssl "$@" 2>&1)"; then
        echo "$0: openssl $1 failed: $out" >&2
        exit 1
    fi
}
key() { ossl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1"; }

key "$dir/ca-key.pem"
ossl req -x509 -new -key "$dir/ca-key.pem" -days "$days" -subj "/CN=prehend-test-ca" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$dir/ca.pem"

# role, extended key usage, subjectAltName entries
issue() {
    local role=$1 usage=$2 alt=$3
    key "$dir/$role-key.pem"
    ossl req -new -key "$dir/$role-key.pem" -subj "/CN=prehend-$role" -out "$dir/$role.csr"
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature"
        echo "extendedKeyUsage=$usage"
        echo "subjectAltName=$alt"
    } >"$dir/$role.ext"
    ossl x509 -req -in "$dir/$role.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca-key.pem" \
        -CAcreateserial -days "$days" -extfile "$dir/$role.ext" -out "$dir/$role.pem"
    rm -f "$dir/$role.csr" "$dir/$role.ext"
}

# The router serves TLS and, toward other routers, connects as a client.
issue router serverAuth,clientAuth "$san"
for role in coordinator worker client; do
    issue "$role" clientAuth "DNS:prehend-$role"
done
rm -f "$dir/ca.srl"
chmod 644 "$dir"/ca.pem "$dir"/router.pem "$dir"/coordinator.pem "$dir"/worker.pem "$dir"/client.pem

# The configs, with this folder's path in place of /etc/prehend/tls (bash replacement: no
# sed metacharacters to escape in the path).
for f in zenohd coordinator worker client; do
    while IFS= read -r line; do
        printf '%s\n' "${line//\/etc\/prehend\/tls/$dir}"
    done <"$here/$f.json5" >"$dir/$f.json5"
done
echo "$dir: ca.pem, router/coordinator/worker/client certificates and json5 configs" >&2
