# The example deployment with mutual TLS: ../example's TLS with a certificate per component,
# and every gRPC server accepting only clients that present a certificate of the deployment's
# CA (../../components/mtls). Same Secrets as ../example:
#
#   deploy/make-tls-secrets.sh acrnav
#   kubectl apply -k deploy/overlays/example-mtls
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

resources:
  - ../../cluster

components:
  - ../../components/tls
  - ../../components/mtls
