apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: meshattn
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/component: server
