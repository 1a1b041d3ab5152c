#!/usr/bin/env bash
# Make the TLS material, role tokens and PostgreSQL password the deploy examples use:
#
#   deploy/gen-secrets.sh [DIR] [SERVER_NAME...]
#
# DIR defaults to deploy/secrets (compose reads it); SERVER_NAMEs are the names the
# coordinator's certificate is valid for (default: coordinator flapfarm-coordinator
# localhost 127.0.0.1). Writes, in DIR:
#   ca.crt ca.key              a private CA (keep ca.key offline in production)
#   server.crt server.key      the coordinator's certificate, signed by the CA
#   client.crt client.key      a client certificate signed by the CA (for mutual TLS)
#   <role>.token               one random token per role: worker submitter reader operator admin
#   campaign.token             a campaign client's token (submitter + reader: submit and watch)
#   bench-agent.token          the bench-agent's token for the coordinator (worker + reader)
#   tokens.toml                the coordinator's token file (SHA-256 of each token)
# and, when DIR is deploy/secrets, deploy/.env with POSTGRES_PASSWORD (the store's owner)
# and READER_DB_PASSWORD (the least-privilege role user SQL runs as) for compose.
# Private keys, tokens, the token file and .env are mode 0600 (only you read them),
# certificates 0644, DIR 0700. Existing files are kept: run it again and nothing
# changes (the modes are set again); delete DIR to start over.
set -euo pipefail
umask 077
here="$(cd "$(dirname "$0")" && pwd)"
dir="${1:-$here/secrets}"
shift || true
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(coordinator flapfarm-coordinator localhost 127.0.0.1)
mkdir -p "$dir"
cd "$dir"

san=""
for n in "${names[@]}"; do
  if [[ "$n" =~ ^[0-9.]+$ || "$n" == *:* ]]; then san+="IP:$n,"; else san+="DNS:$n,"; fi
done
san="${san%,}"

ec=(-newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes)
if [ ! -f ca.crt ]; then
  openssl req -x509 "${ec[@]}" -days 3650 -subj "/CN=flapfarm CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -keyout ca.key -out ca.crt 2>/dev/null
fi
leaf() { # name subject extensions
  [ -f "$1.crt" ] && return 0
  openssl req "${ec[@]}" -subj "/CN=$2" -keyout "$1.key" -out "$1.csr" 2>/dev/null
  openssl x509 -req -in "$1.csr" -CA ca.crt -CAkey ca.key -CAcreateserial -days 825 \
    -extfile <(printf '%s\n' "$3") -out "$1.crt" 2>/dev/null
  rm -f "$1.csr"
}
leaf server "${names[0]}" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth
subjectAltName=$san"
leaf client "flapfarm-client" "basicConstraints=CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth
subjectAltName=DNS:flapfarm-client"

if [ ! -f tokens.toml ]; then
  {
    echo "# Accepted tokens (SHA-256 only). Made by deploy/gen-secrets.sh."
    for role in worker submitter reader operator admin; do
      openssl rand -hex 32 > "$role.token"
      sha=$(printf %s "$(cat "$role.token")" | sha256sum | cut -d' ' -f1)
      printf '\n[[token]]\nname = "%s"\nroles = ["%s"]\nsha256 = "%s"\n' "$role" "$role" "$sha"
    done
    # A campaign client's token (`flapfarm campaign submit --watch`, a batch job): it
    # submits (submitter) and follows and reads what it submitted (reader).
    openssl rand -hex 32 > campaign.token
    sha=$(printf %s "$(cat campaign.token)" | sha256sum | cut -d' ' -f1)
    printf '\n[[token]]\nname = "campaign"\nroles = ["submitter", "reader"]\nsha256 = "%s"\n' "$sha"
    # The bench-agent's token for the coordinator: it delivers results (worker) and
    # reads campaign designs (reader).
    openssl rand -hex 32 > bench-agent.token
    sha=$(printf %s "$(cat bench-agent.token)" | sha256sum | cut -d' ' -f1)
    printf '\n[[token]]\nname = "bench-agent"\nroles = ["worker", "reader"]\nsha256 = "%s"\n' "$sha"
  } > tokens.toml
fi

# Secrets for their owner only; certificates are public. (Compose's containers run as
# uid 10001 and read their key and tokens through bind mounts: deploy/README.md says
# which files to give to that uid.)
chmod 700 .
chmod 644 ./*.crt
chmod 600 ./*.key ./*.token tokens.toml

if [ "$dir" = "$here/secrets" ]; then
  touch "$here/.env"
  chmod 600 "$here/.env"
  # Each password once: an .env from an older version gains the ones it lacks.
  for key in POSTGRES_PASSWORD READER_DB_PASSWORD; do
    grep -q "^$key=" "$here/.env" || printf '%s=%s\n' "$key" "$(openssl rand -hex 24)" >> "$here/.env"
  done
fi
echo "secrets in $dir"
