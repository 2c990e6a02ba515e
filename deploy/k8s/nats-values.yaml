# Values for NATS's official Helm chart (https://github.com/nats-io/k8s):
#   helm repo add nats https://nats-io.github.io/k8s/helm/charts/
#   helm install nats nats/nats -f deploy/k8s/nats-values.yaml
# JetStream with file storage, so a NATS restart loses no unit or record.
# One user per role, with the permissions of deploy/nats/caustic-permissions.conf
# (tests/cluster/permissions.rs checks that the two lists agree); the
# passwords come from the Secret caustic-nats (keys front-end-password and
# worker-password), which the caustic Deployments read too:
#   kubectl create secret generic caustic-nats \
#     --from-literal=front-end-password=... --from-literal=worker-password=...
config:
  jetstream:
    enabled: true
    fileStore:
      enabled: true
      pvc:
        enabled: true
        size: 20Gi
  merge:
    authorization:
      users:
        - user: front-end
          password: << $CAUSTIC_NATS_FRONT_END_PASSWORD >>
          permissions:
            publish: {allow: [">"]}
            subscribe: {allow: [">"]}
        - user: worker
          password: << $CAUSTIC_NATS_WORKER_PASSWORD >>
          permissions:
            publish:
              allow:
                - "$JS.API.INFO"
                - "$JS.API.STREAM.INFO.*"
                - "$JS.API.CONSUMER.INFO.CAUSTIC_UNITS.workers"
                - "$JS.API.CONSUMER.MSG.NEXT.CAUSTIC_UNITS.workers"
                - "$JS.ACK.CAUSTIC_UNITS.>"
                - "caustic.reports.*"
                - "caustic.claims.*"
                - "$JS.API.DIRECT.GET.KV_caustic_jobs.>"
                - "$JS.API.STREAM.MSG.GET.KV_caustic_jobs"
                - "$JS.API.DIRECT.GET.OBJ_caustic_objects.>"
                - "$JS.API.STREAM.MSG.GET.OBJ_caustic_objects"
                - "$JS.API.CONSUMER.CREATE.OBJ_caustic_objects"
                - "$JS.API.CONSUMER.CREATE.OBJ_caustic_objects.>"
                - "$JS.API.CONSUMER.DELETE.OBJ_caustic_objects.>"
                - "$JS.FC.>"
                - "$O.caustic_accumulations.>"
                - "$JS.API.DIRECT.GET.OBJ_caustic_accumulations.>"
                - "$JS.API.STREAM.MSG.GET.OBJ_caustic_accumulations"
                - "$JS.API.STREAM.PURGE.OBJ_caustic_accumulations"
            subscribe: {allow: ["_INBOX.>", "caustic.flush.*"]}
container:
  env:
    CAUSTIC_NATS_FRONT_END_PASSWORD:
      valueFrom: {secretKeyRef: {name: caustic-nats, key: front-end-password}}
    CAUSTIC_NATS_WORKER_PASSWORD:
      valueFrom: {secretKeyRef: {name: caustic-nats, key: worker-password}}
