# The certificates of ../tls issued by cert-manager (cert-manager.io/v1) instead of
# deploy/make-tls-secrets.sh: a self-signed root writes the CA (Secret acrnav-ca, whose key stays
# in that Secret: no pod mounts it), an Issuer signs with it, and one Certificate per component
# writes Secret acrnav-tls-<component> with the keys tls.crt, tls.key and ca.crt that
# ../tls mounts. The same shape as make-tls-secrets.sh: ECDSA P-384 keys in PKCS#8, a server
# and client certificate per component (mutual TLS uses the same files), a client-only
# certificate for the operator (`acrnav status`: kubectl get secret acrnav-tls-operator).
#
# dnsNames are the names the clients dial (deploy/base: acrnav-replay-0.acrnav-replay and
# acrnav-learner), which do not depend on the namespace, plus localhost for port-forwards.
# scripts/validate-deploy.sh checks that every host a client dials is covered.
apiVersion: cert-manager.io/v1
kind: Issuer
metadata:
  name: acrnav-selfsigned
  labels:
    app.kubernetes.io/part-of: acrnav
spec:
  selfSigned: {}
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: acrnav-ca
  labels:
    app.kubernetes.io/part-of: acrnav
spec:
  isCA: true
  commonName: acrnav-ca
  secretName: acrnav-ca
  duration: 87600h # 10 years; the leaves below renew long before it ends
  privateKey:
    algorithm: ECDSA
    size: 384
    encoding: PKCS8
    rotationPolicy: Always
  issuerRef:
    name: acrnav-selfsigned
    kind: Issuer
    group: cert-manager.io
---
apiVersion: cert-manager.io/v1
kind: Issuer
metadata:
  name: acrnav-ca
  labels:
    app.kubernetes.io/part-of: acrnav
spec:
  ca:
    secretName: acrnav-ca
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: acrnav-tls-replay
  labels:
    app.kubernetes.io/part-of: acrnav
spec:
  secretName: acrnav-tls-replay
  commonName: replay
  dnsNames: [acrnav-replay-0.acrnav-replay, acrnav-replay, localhost]
  ipAddresses: [127.0.0.1]
  usages: [digital signature, server auth, client auth]
  duration: 2160h # 90 days
  renewBefore: 360h # 15 days
  privateKey: {algorithm: ECDSA, size: 384, encoding: PKCS8, rotationPolicy: Always}
  issuerRef: {name: acrnav-ca, kind: Issuer, group: cert-manager.io}
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: acrnav-tls-learner
  labels:
    app.kubernetes.io/part-of: acrnav
spec:
  secretName: acrnav-tls-learner
  commonName: learner
  dnsNames: [acrnav-learner, localhost]
  ipAddresses: [127.0.0.1]
  usages: [digital signature, server auth, client auth]
  duration: 2160h
  renewBefore: 360h
  privateKey: {algorithm: ECDSA, size: 384, encoding: PKCS8, rotationPolicy: Always}
  issuerRef: {name: acrnav-ca, kind: Issuer, group: cert-manager.io}
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: acrnav-tls-actor
  labels:
    app.kubernetes.io/part-of: acrnav
spec:
  secretName: acrnav-tls-actor
  commonName: actor
  dnsNames: [acrnav-actor, localhost]
  ipAddresses: [127.0.0.1]
  usages: [digital signature, server auth, client auth]
  duration: 2160h
  renewBefore: 360h
  privateKey: {algorithm: ECDSA, size: 384, encoding: PKCS8, rotationPolicy: Always}
  issuerRef: {name: acrnav-ca, kind: Issuer, group: cert-manager.io}
---
apiVersion: cert-manager.io/v1
kind: Certificate
metadata:
  name: acrnav-tls-operator
  labels:
    app.kubernetes.io/part-of: acrnav
spec:
  secretName: acrnav-tls-operator
  commonName: operator
  usages: [digital signature, client auth]
  duration: 2160h
  renewBefore: 360h
  privateKey: {algorithm: ECDSA, size: 384, encoding: PKCS8, rotationPolicy: Always}
  issuerRef: {name: acrnav-ca, kind: Issuer, group: cert-manager.io}
