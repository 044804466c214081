# acrnav on Kubernetes, namespace-agnostic: replay-server (StatefulSet + headless Service + PVC),
# learner (StatefulSet + Service + PVC) and actor-workers (Deployment, the scaling knob), one
# image, one training config, and NetworkPolicies that admit only acrnav pods to the gRPC ports. Apply an overlay (../overlays/example), not this base: the pods
# mount Secret acrnav-token, which the base does not create (no token is kept in the base).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

labels:
  - pairs:
      app.kubernetes.io/part-of: acrnav
    includeSelectors: false
    includeTemplates: true

resources:
  - replay-server.yaml
  - learner.yaml
  - actor-worker.yaml
  - network-policy.yaml

configMapGenerator:
  - name: acrnav-train
    files:
      - train.toml

images:
  - name: acrnav
    newTag: dev
