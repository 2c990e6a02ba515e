# The front end: the REST/WebSocket API, the viewer, merging and denoising.
# One replica (it owns the job folders and the report consumer).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: caustic-front-end
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels: {app: caustic-front-end}
  template:
    metadata:
      labels: {app: caustic-front-end}
    spec:
      containers:
        - name: caustic
          image: caustic:latest
          args: ["serve", "--cluster", "nats://nats:4222"]
          env:
            - {name: CAUSTIC_ADDR, value: "0.0.0.0:8080"}
            - {name: CAUSTIC_CLUSTER_USER, value: "front-end"}
            - name: CAUSTIC_CLUSTER_PASSWORD
              valueFrom: {secretKeyRef: {name: caustic-nats, key: front-end-password}}
          ports:
            - {containerPort: 8080, name: http}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
          livenessProbe:
            httpGet: {path: /healthz, port: http}
          volumeMounts:
            - {name: data, mountPath: /var/lib/caustic/data}
      # SIGTERM drains: running jobs are checkpointed to the cluster.
      terminationGracePeriodSeconds: 60
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: caustic-data}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: caustic-data
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 20Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: caustic
spec:
  selector: {app: caustic-front-end}
  ports:
    - {port: 80, targetPort: http, name: http}
