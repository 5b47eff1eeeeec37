apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: meshattn
labels:
  - pairs:
      app.kubernetes.io/name: meshattn
    includeSelectors: true
resources:
  - namespace.yaml
  - deployment.yaml
  - service.yaml
  - pdb.yaml
  - networkpolicy.yaml
configMapGenerator:
  - name: meshattn-config
    files:
      - server.json=server.json
images:
  - name: meshattn
    newName: localhost/meshattn
    newTag: dev
