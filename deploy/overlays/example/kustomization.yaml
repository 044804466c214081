# The example deployment, TLS on every gRPC endpoint with a certificate per component (the
# default): ../../cluster (namespace acrnav, image, 8 actors, volumes, token) plus
# ../../components/tls. First create deploy/cluster/token and the TLS Secrets:
#
#   head -c 32 /dev/urandom | base64 | tr -d '\n' > deploy/cluster/token
#   deploy/make-tls-secrets.sh acrnav
#   kubectl apply -k deploy/overlays/example
#
# Client certificates as well: ../example-mtls. No TLS at all: ../example-plaintext.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - ../../cluster

components:
  - ../../components/tls
