# The example deployment with TLS on every gRPC endpoint (../../components/tls). Create Secret
# acrnav-tls (tls.crt, tls.key, ca.crt) in namespace acrnav first; see the component's comments.
#
#   kubectl apply -k deploy/overlays/example-tls
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - ../example

components:
  - ../../components/tls
