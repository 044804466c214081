# The example cluster the overlays share (not applied on its own): namespace acrnav, the image
# from your registry, 8 actor-workers, bigger volumes, and the shared token from ./token. Apply
# one of
#
#   kubectl apply -k deploy/overlays/example            # TLS, a certificate per component (default)
#   kubectl apply -k deploy/overlays/example-mtls       # the same plus client certificates
#   kubectl apply -k deploy/overlays/example-plaintext  # no TLS: a network you trust only
#
# Create ./token (deploy/cluster/token) first (it is git-ignored and never shipped: a token in a
# repository is no secret), e.g.
#   head -c 32 /dev/urandom | base64 | tr -d '\n' > deploy/cluster/token
# `kubectl apply -k` fails without it, and the servers refuse a token under 16 bytes or one that
# reads as a placeholder (`scripts/validate-deploy.sh` checks the same rule).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

namespace: acrnav

# The base labels its own objects; this labels the overlay's (Namespace, Secret) the same way.
labels:
  - pairs:
      app.kubernetes.io/part-of: acrnav
    includeSelectors: false

resources:
  - namespace.yaml
  - ../base

images:
  - name: acrnav
    newName: registry.example.com/acrnav
    newTag: "0.1.0"

# The scaling knob. Keep distributed.actors in ./train.toml equal (the actors' pacing divides the
# learner's budget by distributed.actors).
replicas:
  - name: acrnav-actor
    count: 8

configMapGenerator:
  - name: acrnav-train
    behavior: replace
    files:
      - train.toml

# Secret acrnav-token, key `token`: mounted at /etc/acrnav/token/token in every pod and passed as
# --token-file. The mutating RPCs (insert, publish weights, checkpoint) require it.
secretGenerator:
  - name: acrnav-token
    type: Opaque
    files:
      - token=token

patches:
  - target:
      kind: StatefulSet
      name: acrnav-replay
    patch: |-
      - op: replace
        path: /spec/volumeClaimTemplates/0/spec/resources/requests/storage
        value: 20Gi
  - target:
      kind: StatefulSet
      name: acrnav-learner
    patch: |-
      - op: replace
        path: /spec/volumeClaimTemplates/0/spec/resources/requests/storage
        value: 10Gi

