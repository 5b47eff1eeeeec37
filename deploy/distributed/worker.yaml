# Workers: meshattn-worker runs the deployment's jobs from the shared queue, only those of the
# models in its image (name@version), so a rolling update never mixes versions. SIGTERM: running
# jobs finish for --grace_seconds, the rest go back to the queue; a killed pod's leases expire and
# another process requeues them. Scaled on the backlog (autoscaling.yaml). Port 9464 serves
# /metrics (the jobs it ran, its operator cache) and the probes: /readyz turns 503 when it drains.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: meshattn-worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/component: worker
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
    spec:
      terminationGracePeriodSeconds: 40
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: meshattn-worker
          image: meshattn
          command: ["/usr/local/bin/meshattn-worker"]
          args: ["--database", "$(MESHATTN_DATABASE)", "--blob_directory", "/var/lib/meshattn-shared",
                 "--models", "/opt/meshattn/models", "--workers", "1", "--threads", "2",
                 "--lease_seconds", "10", "--max_attempts", "3", "--grace_seconds", "25",
                 "--memory_budget_bytes", "4294967296", "--cache_memory_bytes", "1073741824",
                 "--cache_disk_bytes", "53687091200", "--metrics_listen", "0.0.0.0:9464"]
          ports:
            - name: metrics
              containerPort: 9464
          readinessProbe:
            httpGet: {path: /readyz, port: metrics}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /healthz, port: metrics}
            initialDelaySeconds: 30
            periodSeconds: 10
            failureThreshold: 6
          env:
            - name: MESHATTN_DATABASE
              valueFrom:
                secretKeyRef:
                  name: meshattn-database
                  key: dsn
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
          resources:
            requests: {cpu: "2", memory: 4Gi}
            limits: {memory: 6Gi}
          volumeMounts:
            - {name: shared, mountPath: /var/lib/meshattn-shared}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: shared
          persistentVolumeClaim: {claimName: meshattn-shared}
        - name: tmp
          emptyDir: {sizeLimit: 1Gi}
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: meshattn-worker
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/component: worker
---
# Workers accept only scrapes and probes of their metrics port; out only to DNS and PostgreSQL.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: meshattn-worker
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/component: worker
  policyTypes: [Ingress, Egress]
  ingress:
    - ports:
        - {port: metrics, protocol: TCP}
  egress:
    - ports:
        - {port: 53, protocol: UDP}
        - {port: 53, protocol: TCP}
    - to:
        - podSelector:
            matchLabels:
              app.kubernetes.io/component: postgres
      ports:
        - {port: 5432, protocol: TCP}
