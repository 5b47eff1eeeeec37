# Stateless replicas: each keeps its own mesh store and operator cache on an emptyDir (route
# requests for one mesh to one replica, e.g. consistent hashing on the mesh id at an L7 proxy, so
# its operators stay warm). SIGTERM: NOT_SERVING, drain_delay_seconds for endpoints to update,
# then in-flight work gets grace_seconds; terminationGracePeriodSeconds covers both.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: meshattn
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/component: server
  template:
    metadata:
      labels:
        app.kubernetes.io/component: server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 40
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: meshattn-server
          image: meshattn
          args: ["--config", "/etc/meshattn/server.json"]
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          readinessProbe:
            grpc:
              port: 50051
              service: meshattn.v1.MeshAttn
            periodSeconds: 5
          livenessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 30
            periodSeconds: 10
            failureThreshold: 6
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 60
          resources:
            requests:
              cpu: "2"
              memory: 3Gi
            limits:
              memory: 6Gi
          volumeMounts:
            - name: config
              mountPath: /etc/meshattn
            - name: data
              mountPath: /var/lib/meshattn
      volumes:
        - name: config
          configMap:
            name: meshattn-config
        - name: data
          emptyDir:
            sizeLimit: 20Gi
