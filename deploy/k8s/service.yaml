# Headless: clients resolve every replica (dns:///meshattn.meshattn.svc:50051 with round_robin),
# since one HTTP/2 connection through a ClusterIP would pin all calls to one pod.
apiVersion: v1
kind: Service
metadata:
  name: meshattn
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
    - name: metrics
      port: 9464
      targetPort: metrics
