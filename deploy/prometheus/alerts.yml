groups:
  - name: meshattn
    rules:
      - alert: MeshattnQueueSaturated
        expr: max by (pod) (meshattn_queue_depth) >= 48
        for: 5m
        labels: {severity: warning}
        annotations:
          summary: "meshattn queue is near capacity on {{ $labels.pod }}"
      - alert: MeshattnQueueWaitHigh
        expr: histogram_quantile(0.99, sum by (le) (rate(meshattn_queue_wait_seconds_bucket[5m]))) > 10
        for: 10m
        labels: {severity: warning}
        annotations:
          summary: "p99 queue wait above 10 s"
      - alert: MeshattnRejecting
        expr: sum(rate(meshattn_requests_total{code="RESOURCE_EXHAUSTED"}[5m])) > 1
        for: 5m
        labels: {severity: warning}
        annotations:
          summary: "meshattn refuses requests for a full queue: scale out"
