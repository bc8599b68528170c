#!/usr/bin/env bash
# A TEST certificate authority and certificates for mutual TLS in cosim (`--tls DIR`):
#   docker/make-test-ca.sh DIR NAME...      e.g. docker/make-test-ca.sh tls plant controller
# writes DIR/ca.pem (+ DIR/ca-key.pem), DIR/orchestrator/{cert,key}.pem (a server and client
# certificate for the hosts localhost, 127.0.0.1, orchestrator and $TLS_HOSTS, comma
# separated) and DIR/NAME/{cert,key}.pem for each participant NAME (whose common name is
# NAME: the access rules match it; a client and server certificate for the hosts localhost,
# 127.0.0.1, NAME and $TLS_HOSTS, since in a mesh, `--mesh`, each participant also accepts
# its peers' connections). Keys are P-256, the
# certificates last $TLS_DAYS days (default 30). For tests and trials: in production use
# your own CA and keep its key off the hosts. Copy to each host only its own NAME/ folder
# and ca.pem (never ca-key.pem).
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: $0 DIR [NAME...]   (NAME: each participant, e.g. plant controller)" >&2
  exit 2
fi
dir=$1; shift
days=${TLS_DAYS:-30}
command -v openssl >/dev/null || { echo "error: openssl is not installed" >&2; exit 1; }
for name in "$@"; do
  case $name in
    orchestrator) echo "error: 'orchestrator' is made anyway; name the participants" >&2; exit 2;;
    *[!A-Za-z0-9_.-]*|'') echo "error: participant name '$name' may only use letters, digits, _ . -" >&2; exit 2;;
  esac
done
umask 077
mkdir -p "$dir"
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

key "$dir/ca-key.pem"
openssl req -x509 -new -key "$dir/ca-key.pem" -sha256 -days "$days" -subj "/CN=cosim test CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
  -out "$dir/ca.pem"

# sign NAME CN EXTFILE
sign() {
  mkdir -p "$dir/$1"
  key "$dir/$1/key.pem"
  openssl req -new -key "$dir/$1/key.pem" -subj "/CN=$2" -out "$tmp/$1.csr"
  openssl x509 -req -in "$tmp/$1.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca-key.pem" \
    -CAcreateserial -CAserial "$tmp/ca.srl" -days "$days" -sha256 -extfile "$3" \
    -out "$dir/$1/cert.pem" 2>/dev/null
}

extra_sans=""
IFS=, read -ra extra <<< "${TLS_HOSTS:-}"
for host in "${extra[@]}"; do
  [ -z "$host" ] && continue
  if [[ $host =~ ^[0-9.]+$ ]]; then extra_sans="$extra_sans,IP:$host"; else extra_sans="$extra_sans,DNS:$host"; fi
done
# ext NAME: the extensions of NAME's certificate (server and client, its hosts)
ext() {
  cat > "$tmp/$1.ext" <<EXT
basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=DNS:localhost,IP:127.0.0.1,DNS:$1$extra_sans
EXT
}
sans="DNS:localhost,IP:127.0.0.1,DNS:orchestrator$extra_sans"
for name in orchestrator "$@"; do
  ext "$name"
  sign "$name" "$name" "$tmp/$name.ext"
done
chmod 644 "$dir/ca.pem" "$dir"/*/cert.pem
echo "test CA and certificates in $dir: ca.pem, orchestrator/ ($sans)${*:+, }$*" >&2
