# Three NATS servers in one JetStream cluster in place of compose.yaml's one,
# and caustic's streams, buckets and object stores kept on all three:
#   docker compose -f deploy/compose.yaml -f deploy/compose.nats-cluster.yaml up
# Any one NATS server may stop or be cut off mid-job and the job finishes
# with nothing lost (docs/cluster.md, "Replication").
x-nats: &nats
  image: nats:2.10-alpine
  command: ["-c", "/etc/nats/cluster.conf"]
  volumes:
    - ./nats:/etc/nats:ro

services:
  nats:
    command: ["-c", "/etc/nats/cluster.conf"]
    environment:
      NATS_SERVER_NAME: nats-1

  nats-2:
    <<: *nats
    environment:
      NATS_SERVER_NAME: nats-2
      CAUSTIC_NATS_FRONT_END_PASSWORD: ${CAUSTIC_NATS_FRONT_END_PASSWORD:?}
      CAUSTIC_NATS_WORKER_PASSWORD: ${CAUSTIC_NATS_WORKER_PASSWORD:?}
    volumes:
      - ./nats:/etc/nats:ro
      - nats-2-data:/data

  nats-3:
    <<: *nats
    environment:
      NATS_SERVER_NAME: nats-3
      CAUSTIC_NATS_FRONT_END_PASSWORD: ${CAUSTIC_NATS_FRONT_END_PASSWORD:?}
      CAUSTIC_NATS_WORKER_PASSWORD: ${CAUSTIC_NATS_WORKER_PASSWORD:?}
    volumes:
      - ./nats:/etc/nats:ro
      - nats-3-data:/data

  front-end:
    command: ["serve", "--cluster", "nats://nats:4222,nats://nats-2:4222,nats://nats-3:4222"]
    environment:
      CAUSTIC_CLUSTER_REPLICAS: "3"
    depends_on: [nats, nats-2, nats-3]

  worker:
    command: ["worker", "--cluster", "nats://nats:4222,nats://nats-2:4222,nats://nats-3:4222"]
    environment:
      CAUSTIC_CLUSTER_REPLICAS: "3"
    depends_on: [nats, nats-2, nats-3, front-end]

volumes:
  nats-2-data:
  nats-3-data:
