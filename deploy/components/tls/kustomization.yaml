# TLS (rustls) on every gRPC endpoint of replay-server, learner and actor-workers, with a
# certificate per component, so that no pod holds another component's private key. Included by
# ../../overlays/example (the default), ../../overlays/example-mtls and
# ../../overlays/example-cert-manager (where cert-manager writes the Secrets). Otherwise create
# the three Secrets in the namespace first:
#
#   deploy/make-tls-secrets.sh acrnav          # acrnav certs + kubectl create secret, per component
#
# Secret acrnav-tls-<component> (replay, learner, actor), keys tls.crt, tls.key, ca.crt: the
# component's certificate (signed by ca.crt; server and client use, SANs covering the names the
# clients dial: acrnav-replay-0.acrnav-replay, acrnav-learner, and their .<namespace>.svc forms)
# and the CA every component trusts. The servers get --tls-cert/--tls-key, the clients (learner,
# actors) --tls-ca, and the addresses turn https://. The kubelet probes stay on the plaintext
# health-only port 8081 (--health-listen): native gRPC probes cannot speak TLS. A certificate
# manager writing the same three keys can replace the script (the Secret names are the
# contract): ../cert-manager does it with cert-manager's Certificates.
#
# The `test` operations pin the argument positions of the base: if the base's args move, the
# render fails here instead of silently producing a half-TLS deployment.
apiVersion: kustomize.config.k8s.io/v1alpha1
kind: Component

patches:
  - target:
      kind: StatefulSet
      name: acrnav-replay
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/name
        value: replay-server
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-key=/etc/acrnav/tls/tls.key
      - op: add
        path: /spec/template/spec/containers/0/volumeMounts/-
        value: {name: tls, mountPath: /etc/acrnav/tls, readOnly: true}
      - op: add
        path: /spec/template/spec/volumes/-
        value: {name: tls, secret: {secretName: acrnav-tls-replay, defaultMode: 0440}}
      - op: add
        path: /spec/template/metadata/annotations/prometheus.io~1scheme
        value: https
  - target:
      kind: StatefulSet
      name: acrnav-learner
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/2
        value: --replay=http://acrnav-replay-0.acrnav-replay:50051
      - op: replace
        path: /spec/template/spec/containers/0/args/2
        value: --replay=https://acrnav-replay-0.acrnav-replay:50051
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-key=/etc/acrnav/tls/tls.key
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-ca=/etc/acrnav/tls/ca.crt
      - op: add
        path: /spec/template/spec/containers/0/volumeMounts/-
        value: {name: tls, mountPath: /etc/acrnav/tls, readOnly: true}
      - op: add
        path: /spec/template/spec/volumes/-
        value: {name: tls, secret: {secretName: acrnav-tls-learner, defaultMode: 0440}}
      - op: add
        path: /spec/template/metadata/annotations/prometheus.io~1scheme
        value: https
  - target:
      kind: Deployment
      name: acrnav-actor
    patch: |-
      - op: test
        path: /spec/template/spec/containers/0/args/3
        value: --replay=http://acrnav-replay-0.acrnav-replay:50051
      - op: replace
        path: /spec/template/spec/containers/0/args/3
        value: --replay=https://acrnav-replay-0.acrnav-replay:50051
      - op: test
        path: /spec/template/spec/containers/0/args/4
        value: --learner=http://acrnav-learner:50052
      - op: replace
        path: /spec/template/spec/containers/0/args/4
        value: --learner=https://acrnav-learner:50052
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-cert=/etc/acrnav/tls/tls.crt
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-key=/etc/acrnav/tls/tls.key
      - op: add
        path: /spec/template/spec/containers/0/args/-
        value: --tls-ca=/etc/acrnav/tls/ca.crt
      - op: add
        path: /spec/template/spec/containers/0/volumeMounts/-
        value: {name: tls, mountPath: /etc/acrnav/tls, readOnly: true}
      - op: add
        path: /spec/template/spec/volumes/-
        value: {name: tls, secret: {secretName: acrnav-tls-actor, defaultMode: 0440}}
      - op: add
        path: /spec/template/metadata/annotations/prometheus.io~1scheme
        value: https
