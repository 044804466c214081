# The Secrets of ../tls (acrnav-tls-replay, -learner, -actor) written and renewed by cert-manager
# (https://cert-manager.io, v1 API; install it in the cluster first) instead of
# deploy/make-tls-secrets.sh: certificates.yaml. Include after ../tls (and ../mtls, if used).
#
# The servers read their certificate and key at start; they do not reload them. cert-manager
# renews each leaf 15 days before it expires (90 days), so a pod must restart within those 15
# days. The pod templates carry the annotation of Stakater Reloader
# (secret.reloader.stakater.com/reload), which rolls a workload when its Secret changes; without
# Reloader, run `kubectl -n acrnav rollout restart statefulset/acrnav-replay
# statefulset/acrnav-learner deployment/acrnav-actor` after a renewal
# (`kubectl -n acrnav get certificates` shows the renewal times). The replay-server and the
# learner resume from their checkpoint volumes; the actors reconnect.
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component

resources:
  - certificates.yaml

patches:
  - target:
      kind: StatefulSet
      name: acrnav-replay
    patch: |-
      - op: add
        path: /spec/template/metadata/annotations/secret.reloader.stakater.com~1reload
        value: acrnav-tls-replay
  - target:
      kind: StatefulSet
      name: acrnav-learner
    patch: |-
      - op: add
        path: /spec/template/metadata/annotations/secret.reloader.stakater.com~1reload
        value: acrnav-tls-learner
  - target:
      kind: Deployment
      name: acrnav-actor
    patch: |-
      - op: add
        path: /spec/template/metadata/annotations/secret.reloader.stakater.com~1reload
        value: acrnav-tls-actor
