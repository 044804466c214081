#!/usr/bin/env bash
# The TLS Secrets of deploy/overlays/example and example-mtls: a private CA and a certificate per
# component (acrnav certs --component), one Secret per component, so no pod holds another's key.
#
#   deploy/make-tls-secrets.sh NAMESPACE [DIR]            # create them in the cluster (kubectl)
#   DRY_RUN=1 deploy/make-tls-secrets.sh NAMESPACE [DIR]  # print the Secrets as YAML instead
#
# DIR (default ./acrnav-tls, must not exist) keeps the files: ca.crt, and per component
# tls.crt, tls.key, ca.crt; operator/ is a client-only certificate for `acrnav status` against
# example-mtls (--tls-ca DIR/ca.crt --tls-client-cert DIR/operator/tls.crt --tls-client-key
# DIR/operator/tls.key). The CA's key is never written: to rotate, run this again and restart.
# ACRNAV: the acrnav binary (default: acrnav on PATH, else ./target/release/acrnav).
set -euo pipefail
ns="${1:?usage: make-tls-secrets.sh NAMESPACE [DIR]}"
dir="${2:-./acrnav-tls}"
acrnav="${ACRNAV:-$(command -v acrnav || echo ./target/release/acrnav)}"
if [ -e "$dir" ]; then
  echo "make-tls-secrets: $dir exists; remove it or name another folder (nothing was changed)" >&2
  exit 1
fi
# The names the clients dial (deploy/base: StatefulSet acrnav-replay behind the headless Service
# acrnav-replay, Service acrnav-learner), short and namespaced; localhost for port-forwards.
svc() { printf '%s,%s.%s.svc,%s.%s.svc.cluster.local' "$1" "$1" "$ns" "$1" "$ns"; }
local_names="localhost,127.0.0.1"
"$acrnav" certs --out "$dir" \
  --component "replay=$(svc acrnav-replay-0.acrnav-replay),$(svc acrnav-replay),$local_names" \
  --component "learner=$(svc acrnav-learner),$local_names" \
  --component "actor=acrnav-actor,$local_names" \
  --component operator
for c in replay learner actor; do
  args=(-n "$ns" create secret generic "acrnav-tls-$c"
        --from-file="$dir/$c/tls.crt" --from-file="$dir/$c/tls.key" --from-file="$dir/$c/ca.crt")
  if [ -n "${DRY_RUN:-}" ]; then
    kubectl "${args[@]}" --dry-run=client -o yaml
    echo "---"
  else
    kubectl "${args[@]}"
  fi
done
