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
      automountServiceAccountToken: false  # the server never talks to the Kubernetes API
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: meshattn-server
          image: meshattn
          args: ["--config", "/etc/meshattn/server.json"]
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9464
          # gRPC is served with TLS, which the kubelet's gRPC probe cannot speak: the probes use
          # the plain HTTP endpoints of the metrics port (/readyz follows the gRPC health status).
          readinessProbe:
            httpGet:
              path: /readyz
              port: metrics
            periodSeconds: 5
          livenessProbe:
            httpGet:
              path: /healthz
              port: metrics
            initialDelaySeconds: 30
            periodSeconds: 10
            failureThreshold: 6
          startupProbe:
            httpGet:
              path: /readyz
              port: metrics
            periodSeconds: 2
            failureThreshold: 60
          resources:
            requests:
              cpu: "2"
              memory: 3Gi
              ephemeral-storage: 2Gi
            limits:
              memory: 6Gi
              ephemeral-storage: 24Gi  # the data volume's 20Gi, /tmp and logs
          volumeMounts:
            - name: config
              mountPath: /etc/meshattn
              readOnly: true
            - name: tls
              mountPath: /etc/meshattn/tls
              readOnly: true
            - name: auth
              mountPath: /etc/meshattn/auth
              readOnly: true
            - name: data
              mountPath: /var/lib/meshattn
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: meshattn-config
        # Created by the operator, see deploy/README.md: a kubernetes.io/tls secret and a file of
        # bearer tokens, one per line.
        - name: tls
          secret:
            secretName: meshattn-tls
            defaultMode: 0440
        - name: auth
          secret:
            secretName: meshattn-auth
            defaultMode: 0440
        - name: data
          emptyDir:
            sizeLimit: 20Gi
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
