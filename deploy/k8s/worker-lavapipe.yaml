# CPU workers on Mesa lavapipe: no GPU needed. Their units are sized to
# their measured speed, so they share jobs with GPU workers without holding
# them up.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: caustic-worker-lavapipe
spec:
  replicas: 1
  selector:
    matchLabels: {app: caustic-worker, adapter: cpu}
  template:
    metadata:
      labels: {app: caustic-worker, adapter: cpu}
    spec:
      containers:
        - name: caustic
          image: caustic:latest
          args: ["--adapter", "cpu", "worker", "--cluster", "nats://nats:4222"]
          env:
            - name: CAUSTIC_WORKER_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - {name: CAUSTIC_CLUSTER_USER, value: "worker"}
            - name: CAUSTIC_CLUSTER_PASSWORD
              valueFrom: {secretKeyRef: {name: caustic-nats, key: worker-password}}
          resources:
            requests: {cpu: "4", memory: 4Gi}
