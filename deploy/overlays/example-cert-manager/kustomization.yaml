# The example deployment with mutual TLS (../example-mtls) whose certificates cert-manager
# issues and renews (../../components/cert-manager) instead of deploy/make-tls-secrets.sh.
# Install cert-manager in the cluster first, create deploy/cluster/token, then:
#
#   kubectl apply -k deploy/overlays/example-cert-manager
#   kubectl -n acrnav wait --for=condition=Ready certificate --all   # the Secrets exist now
#
# The pods wait in ContainerCreating until their Secret exists. `acrnav status` needs the
# operator's client certificate: kubectl -n acrnav get secret acrnav-tls-operator -o yaml.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

# The namespace of ../../cluster, for the component's Issuers and Certificates too (they must
# live beside the Secrets they write).
namespace: acrnav

resources:
  - ../../cluster

components:
  - ../../components/tls
  - ../../components/mtls
  - ../../components/cert-manager
