# Shared-memory variant for one big node: replay-server, learner and 2 actor-workers as
# containers of one pod (StatefulSet acrnav-replay), sharing a memory-backed emptyDir at /dev/shm
# and an emptyDir at /tmp/iceoryx2, so transitions and policies go zero-copy over iceoryx2
# (run name `acrnav`) as in `acrnav run` on one machine. The learner StatefulSet and the actor
# Deployment of the base are removed; replay and learner checkpoints share the pod's PVC.
# More actors: add containers actor-2, ... (own ports), and raise --max-actors and
# distributed.actors in ./train.toml to match.
#
#   kubectl apply -k deploy/overlays/shm-colocated
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

namespace: acrnav-shm

# The base labels its own objects; this labels the overlay's (Namespace, Secret) the same way.
labels:
  - pairs:
      app.kubernetes.io/part-of: acrnav
    includeSelectors: false

resources:
  - namespace.yaml
  - ../../base

# The base set the tag of its own containers; the containers added here need it too.
images:
  - name: acrnav
    newTag: dev

configMapGenerator:
  - name: acrnav-train
    behavior: replace
    files:
      - train.toml

# Create ./token (git-ignored) with a random secret first (see ../example/kustomization.yaml).
secretGenerator:
  - name: acrnav-token
    type: Opaque
    files:
      - token=token

patches:
  - path: colocated.yaml
  - patch: |-
      $patch: delete
      apiVersion: apps/v1
      kind: StatefulSet
      metadata:
        name: acrnav-learner
  - patch: |-
      $patch: delete
      apiVersion: apps/v1
      kind: Deployment
      metadata:
        name: acrnav-actor
  # The learner now runs in the replay-server's pod: point its Service there, at its own ports.
  - target:
      kind: Service
      name: acrnav-learner
    patch: |-
      - op: replace
        path: /spec/selector/app.kubernetes.io~1component
        value: replay-server
      - op: test
        path: /spec/ports/0/name
        value: grpc
      - op: replace
        path: /spec/ports/0/targetPort
        value: learner-grpc
      - op: test
        path: /spec/ports/1/name
        value: metrics
      - op: replace
        path: /spec/ports/1/targetPort
        value: learner-metrics
