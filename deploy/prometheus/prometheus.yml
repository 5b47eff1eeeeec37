# Scrapes meshattn-server: a single host on 127.0.0.1:9464, and every Kubernetes replica through
# the headless Service's DNS records.
global:
  scrape_interval: 15s
scrape_configs:
  - job_name: meshattn-local
    static_configs:
      - targets: ["127.0.0.1:9464"]
  - job_name: meshattn-replicas
    # Every replica behind the headless Service (deploy/k8s/service.yaml).
    dns_sd_configs:
      - names: [meshattn.meshattn.svc.cluster.local]
        type: A
        port: 9464
rule_files:
  - alerts.yml
