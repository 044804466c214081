# Mutual TLS on top of ../tls (include both, tls first): every gRPC server accepts only clients
# presenting a certificate signed by the deployment's CA (--tls-client-ca), and the learner and
# the actors present their own component certificate (--tls-client-cert/--tls-client-key, the
# same files as their server identity: deploy/make-tls-secrets.sh issues them for both uses).
# A pod that reaches a gRPC port despite the NetworkPolicies, but holds no certificate of this
# CA, fails the TLS handshake before any request; the shared token is still checked after it.
# `acrnav status` needs a client certificate too: make-tls-secrets.sh writes one
# (operator/tls.crt, client only) for --tls-client-cert/--tls-client-key.
#
# The `test` operations check that ../tls ran first (the server flags are in place). They pin
# positions in ../../cluster's manifests: the replay-server's --tls-cert is its ninth flag, after
# the base's seven and the cluster's --obs-dim.
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component

patches:
  - target:
      kind: StatefulSet
      name: acrnav-replay
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/8
        value: --tls-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-client-ca=/etc/acrnav/tls/ca.crt
  - target:
      kind: StatefulSet
      name: acrnav-learner
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/8
        value: --tls-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-client-ca=/etc/acrnav/tls/ca.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-client-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-client-key=/etc/acrnav/tls/tls.key
  - target:
      kind: Deployment
      name: acrnav-actor
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/9
        value: --tls-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-client-ca=/etc/acrnav/tls/ca.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-client-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-client-key=/etc/acrnav/tls/tls.key
