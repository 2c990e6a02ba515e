# GPU workers: one per GPU. "graphics" in NVIDIA_DRIVER_CAPABILITIES makes
# the NVIDIA runtime mount its Vulkan driver; without it caustic would find
# only lavapipe (the worker logs the adapter it picked).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: caustic-worker-gpu
spec:
  replicas: 2
  selector:
    matchLabels: {app: caustic-worker, adapter: gpu}
  template:
    metadata:
      labels: {app: caustic-worker, adapter: gpu}
    spec:
      containers:
        - name: caustic
          image: caustic:latest
          args: ["--adapter", "gpu", "worker", "--cluster", "nats://nats:4222"]
          env:
            - {name: NVIDIA_DRIVER_CAPABILITIES, value: "compute,graphics,utility"}
            - name: CAUSTIC_WORKER_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - {name: CAUSTIC_CLUSTER_USER, value: "worker"}
            - name: CAUSTIC_CLUSTER_PASSWORD
              valueFrom: {secretKeyRef: {name: caustic-nats, key: worker-password}}
          resources:
            limits:
              nvidia.com/gpu: 1
