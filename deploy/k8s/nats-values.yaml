# Values for NATS's official Helm chart (https://github.com/nats-io/k8s):
#   helm repo add nats https://nats-io.github.io/k8s/helm/charts/
#   helm install nats nats/nats -f deploy/k8s/nats-values.yaml
# JetStream with file storage, so a NATS restart loses no unit or record.
config:
  jetstream:
    enabled: true
    fileStore:
      enabled: true
      pvc:
        enabled: true
        size: 20Gi
