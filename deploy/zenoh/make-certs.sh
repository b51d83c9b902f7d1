#!/usr/bin/env bash
# Makes the certificates and zenoh profiles of a multi-host actgen run (docs/multi-host.md):
# a certificate authority, the router's certificate, one certificate per service, and from the
# templates beside this script a router profile and one client profile per service.
#
#   deploy/zenoh/make-certs.sh OUT_DIR --router HOST:PORT [--router-name NAME]... [--actors N] [--days D]
#
# HOST:PORT is where clients reach the router (an address or a DNS name); the router's
# certificate names it, plus every --router-name, localhost and 127.0.0.1. Each certificate's
# common name is its role (actgen-learner, actgen-actor, ...): the router's access control
# decides by role what a client may publish. Keys never leave OUT_DIR: copy to each host only
# ca.pem and that host's own .key, .pem and .json5. Run it again to renew (a new CA each time).
set -euo pipefail

usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }
[ $# -ge 1 ] || usage
out="$1"; shift
router="" actors=2 days=365 names=()
while [ $# -gt 0 ]; do
  case "$1" in
    --router) router="$2"; shift 2 ;;
    --router-name) names+=("$2"); shift 2 ;;
    --actors) actors="$2"; shift 2 ;;
    --days) days="$2"; shift 2 ;;
    *) usage ;;
  esac
done
[ -n "$router" ] || { echo "make-certs.sh: error: --router HOST:PORT is required" >&2; exit 2; }
[[ "$actors" =~ ^[0-9]+$ ]] && [ "$actors" -ge 1 ] || { echo "make-certs.sh: error: --actors must be a positive number" >&2; exit 2; }
command -v openssl >/dev/null || { echo "make-certs.sh: error: openssl is required" >&2; exit 2; }

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
mkdir -p "$out"
out="$(cd "$out" && pwd)"
umask 077

san_entry() {  # an IP address or a DNS name, as a subjectAltName entry
  if [[ "$1" =~ ^[0-9.]+$ || "$1" == *:* ]]; then echo "IP:$1"; else echo "DNS:$1"; fi
}

key_and_request() {  # name, common name
  openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout "$out/$1.key" \
    -subj "/O=actgen/CN=$2" -out "$out/$1.csr" 2>/dev/null
}

sign() {  # name, extensions
  printf '%s\n' "$2" >"$out/$1.ext"
  openssl x509 -req -in "$out/$1.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
    -days "$days" -sha256 -extfile "$out/$1.ext" -out "$out/$1.pem" 2>/dev/null
  rm -f "$out/$1.csr" "$out/$1.ext"
}

openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout "$out/ca.key" \
  -subj "/O=actgen/CN=actgen run CA" -days "$days" -sha256 -out "$out/ca.pem" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null

router_host="${router%:*}"
router_host="${router_host#[}"; router_host="${router_host%]}"
sans="DNS:localhost,IP:127.0.0.1,$(san_entry "$router_host")"
for name in "${names[@]}"; do sans+=",$(san_entry "$name")"; done
key_and_request router actgen-router
sign router "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth
subjectAltName=$sans"
sed -e "s|@CERTS@|$out|g" -e "s|@PORT@|${router##*:}|g" "$here/router.json5" >"$out/router.json5"

client() {  # file name, role
  key_and_request "$1" "actgen-$2"
  sign "$1" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
  sed -e "s|@CERTS@|$out|g" -e "s|@ROUTER@|$router|g" -e "s|@NAME@|$1|g" "$here/client.json5" >"$out/$1.json5"
}

for role in embedder learner evaluator launcher; do client "$role" "$role"; done
for ((i = 0; i < actors; i++)); do client "actor-$i" actor; done
rm -f "$out/ca.srl"
echo "make-certs.sh: certificates and profiles for a router at $router and $actors actors in $out"
