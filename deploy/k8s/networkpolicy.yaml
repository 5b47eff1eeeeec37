# Only gRPC and the metrics port are reachable, and the pod opens no connection of its own
# (no egress: it needs no DNS, no API server and no outside service). Widen `from` to the
# namespaces of your clients, gateway and Prometheus.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: meshattn
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/component: server
  policyTypes:
    - Ingress
    - Egress
  ingress:
    - ports:
        - port: grpc
          protocol: TCP
        - port: metrics
          protocol: TCP
  egress: []
