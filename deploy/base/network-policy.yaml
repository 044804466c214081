# Who may connect to the acrnav pods. Nothing, by default (acrnav-default-deny); then:
# - acrnav-internal: any port, from the acrnav pods of this namespace only. That covers every
#   gRPC port (replay-server 50051, learner 50052, actor monitors 50053-), so no other pod, no
#   other namespace and nothing outside the cluster can reach Replay, Policy or Monitor, token
#   or not;
# - acrnav-metrics: the Prometheus ports (9090-9093: the base uses 9090, the colocated overlay
#   9090-9093) from namespaces labelled acrnav.io/metrics-scraper: "true" (label the namespace
#   of your Prometheus; with --protect-monitoring /metrics also needs the token).
# Health probes come from the kubelet on the pod's node, which NetworkPolicy always admits.
# Enforced only by a CNI that implements NetworkPolicy (Calico, Cilium, ...); elsewhere these
# objects are accepted and ignored, so keep the token and TLS on as well.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: acrnav-default-deny
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: acrnav
  policyTypes:
    - Ingress
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: acrnav-internal
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: acrnav
  policyTypes:
    - Ingress
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: acrnav
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: acrnav-metrics
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: acrnav
  policyTypes:
    - Ingress
  ingress:
    - from:
        - namespaceSelector:
            matchLabels:
              acrnav.io/metrics-scraper: "true"
      ports:
        - protocol: TCP
          port: 9090
          endPort: 9093
