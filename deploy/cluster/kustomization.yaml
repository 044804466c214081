# The example cluster the overlays share (not applied on its own): namespace acrnav, the image
# from your registry, 8 actor-workers training the navigation recipe (./train.toml, configs/nav.toml),
# the replay-server sized for it, bigger volumes, and the shared token from ./token. Apply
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
  # The replay-server for ./train.toml, the navigation recipe: 124-float observations (40 LiDAR
  # sectors x (1 + 2 history deltas) + 4; the base's default, 44, is the paper protocol's), so
  # 1006 B per transition (4 x (2 x 124 + 2 + 1) + 2), 1.87 GiB for 2e6 of them, and as much again
  # for the checkpoints' shadow copy: 3.75 GiB resident from the first checkpoint on (the base's
  # 2 Gi / 3 Gi hold the paper protocol's 366 B transitions). `scripts/validate-deploy.sh` checks
  # --obs-dim against train.toml and the memory limit against both copies.
  - target:
      kind: StatefulSet
      name: acrnav-replay
    patch: |-
      - op: replace
        path: /spec/volumeClaimTemplates/0/spec/resources/requests/storage
        value: 20Gi
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --obs-dim=124
      - op: replace
        path: /spec/template/spec/containers/0/resources/requests/memory
        value: 4Gi
      - op: replace
        path: /spec/template/spec/containers/0/resources/limits/memory
        value: 5Gi
  - target:
      kind: StatefulSet
      name: acrnav-learner
    patch: |-
      - op: replace
        path: /spec/volumeClaimTemplates/0/spec/resources/requests/storage
        value: 10Gi

