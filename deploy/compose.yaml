# caustic as a cluster on one host: NATS JetStream, the front end and two
# workers (docs/cluster.md). `docker compose -f deploy/compose.yaml up`, then
# open http://localhost:8080. Workers find the GPU through the NVIDIA
# container toolkit where it is installed, else render on lavapipe. NATS
# admits one user per role (deploy/nats/): set CAUSTIC_NATS_FRONT_END_PASSWORD
# and CAUSTIC_NATS_WORKER_PASSWORD in the environment or an .env file;
# CAUSTIC_IMAGE names another image (a registry's), CAUSTIC_PORT another port.
services:
  nats:
    image: nats:2.10-alpine
    command: ["-c", "/etc/nats/nats.conf"]
    environment:
      CAUSTIC_NATS_FRONT_END_PASSWORD: ${CAUSTIC_NATS_FRONT_END_PASSWORD:?set a password for the front end}
      CAUSTIC_NATS_WORKER_PASSWORD: ${CAUSTIC_NATS_WORKER_PASSWORD:?set a password for the workers}
    volumes:
      - ./nats:/etc/nats:ro
      - nats-data:/data

  front-end:
    build: ..
    image: ${CAUSTIC_IMAGE:-caustic}
    command: ["serve", "--cluster", "nats://nats:4222"]
    environment:
      CAUSTIC_ADDR: 0.0.0.0:8080
      CAUSTIC_CLUSTER_USER: front-end
      CAUSTIC_CLUSTER_PASSWORD: ${CAUSTIC_NATS_FRONT_END_PASSWORD:?}
    ports:
      - "${CAUSTIC_PORT:-8080}:8080"
    volumes:
      - caustic-data:/var/lib/caustic/data
    depends_on: [nats]
    restart: unless-stopped

  worker:
    image: ${CAUSTIC_IMAGE:-caustic}
    command: ["worker", "--cluster", "nats://nats:4222"]
    environment:
      CAUSTIC_CLUSTER_USER: worker
      CAUSTIC_CLUSTER_PASSWORD: ${CAUSTIC_NATS_WORKER_PASSWORD:?}
    deploy:
      replicas: 2
    depends_on: [nats, front-end]
    # The image's HEALTHCHECK asks the HTTP server, which workers do not run.
    healthcheck:
      disable: true
    restart: unless-stopped

volumes:
  nats-data:
  caustic-data:
