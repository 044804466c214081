# The example deployment without TLS (../../cluster alone): the token crosses the network in
# the clear, so use it only on a network you trust (a single-tenant cluster, or one whose CNI
# encrypts pod traffic). The default is ../example (TLS).
#
#   kubectl apply -k deploy/overlays/example-plaintext
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - ../../cluster
