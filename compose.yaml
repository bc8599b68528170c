# docker compose deployment of one experiment: a Zenoh router as the rendezvous, the
# orchestrator (`cosim run --external`) and each participant (`cosim serve`) in its own
# container, on one private network with no way out (internal), explicit Zenoh endpoints
# and multicast scouting off (it does not cross containers).
#   docker compose up --abort-on-container-exit --exit-code-from orchestrator
#   CONTROLLER=pd docker compose up ...                 (swap the control law)
#   EXPERIMENT=experiments/gp_online.toml docker compose --profile gp up ...
# Variables: EXPERIMENT (path under /opt/cosim, default experiments/quickstart.toml),
# CONTROLLER (law, default: the experiment's), COSIM_RUN_ARGS (more `cosim run` options,
# e.g. "--set links.command.delay=3"), RUN_NAME (run folder under RUNS_DIR, default
# compose), EXPERIMENTS_DIR and RUNS_DIR (host folders mounted, default ./experiments and
# ./runs), HUMAN / GP / FMU (participant names of the optional profiles), COSIM_IMAGE,
# BASE_IMAGE, COSIM_USER (uid:gid the services run as).
x-cosim: &cosim
  image: ${COSIM_IMAGE:-cosim:latest}
  build:
    context: .
    args:
      BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
  user: ${COSIM_USER:-0:0}
  networks: [cosim]
  volumes:
    - ${EXPERIMENTS_DIR:-./experiments}:/opt/cosim/experiments:ro
    - ${RUNS_DIR:-./runs}:/opt/cosim/runs

# A participant: `cosim serve NAME` against the router, then it lingers (docker/linger.sh)
# so that its exit does not stop the orchestrator before the run folder is written.
x-participant: &participant
  <<: *cosim
  depends_on: [router]
  entrypoint: ["/opt/cosim/docker/linger.sh", "cosim"]
  environment:
    COSIM_ROUTER: ${COSIM_ROUTER:-tcp/router:7447}
    COSIM_PEER_LISTEN: ${COSIM_PEER_LISTEN:-tcp/0.0.0.0:7448}
    EXPERIMENT: ${EXPERIMENT:-experiments/quickstart.toml}

services:
  # The rendezvous: participants connect here, the router connects to the orchestrator,
  # and gossip lets the peers open direct links to each other.
  router:
    <<: *cosim
    command: >-
      router --listen ${COSIM_ROUTER_LISTEN:-tcp/0.0.0.0:7447}
      --connect ${COSIM_ORCHESTRATOR:-tcp/orchestrator:7447}

  orchestrator:
    <<: *cosim
    # `docker compose` stopping the run (Ctrl-C, another container gone) is a Ctrl-C to
    # cosim: it aborts the participants and still writes the run folder.
    stop_signal: SIGINT
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        exec cosim run "$$EXPERIMENT" --external --listen "$$COSIM_LISTEN"
        --out "runs/$$RUN_NAME" $${CONTROLLER:+--set participants.controller.law=$$CONTROLLER}
        $$COSIM_RUN_ARGS
    environment:
      EXPERIMENT: ${EXPERIMENT:-experiments/quickstart.toml}
      CONTROLLER: ${CONTROLLER:-}
      COSIM_RUN_ARGS: ${COSIM_RUN_ARGS:-}
      COSIM_LISTEN: ${COSIM_ORCHESTRATOR_LISTEN:-tcp/0.0.0.0:7447}
      RUN_NAME: ${RUN_NAME:-compose}
      COSIM_NET_PROBE_PERIOD: ${COSIM_NET_PROBE_PERIOD:-0.2}

  plant:
    <<: *participant
    command: >-
      serve plant --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ROUTER:-tcp/router:7447} --listen ${COSIM_PEER_LISTEN:-tcp/0.0.0.0:7448}

  controller:
    <<: *participant
    command: >-
      serve controller --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ROUTER:-tcp/router:7447} --listen ${COSIM_PEER_LISTEN:-tcp/0.0.0.0:7448}

  # Optional participants, for experiments that have them: --profile human|gp|fmu.
  human:
    <<: *participant
    profiles: [human]
    command: >-
      serve ${HUMAN:-human} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ROUTER:-tcp/router:7447} --listen ${COSIM_PEER_LISTEN:-tcp/0.0.0.0:7448}

  gp:
    <<: *participant
    profiles: [gp]
    command: >-
      serve ${GP:-gp} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ROUTER:-tcp/router:7447} --listen ${COSIM_PEER_LISTEN:-tcp/0.0.0.0:7448}

  fmu:
    <<: *participant
    profiles: [fmu]
    command: >-
      serve ${FMU:-motor} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ROUTER:-tcp/router:7447} --listen ${COSIM_PEER_LISTEN:-tcp/0.0.0.0:7448}

networks:
  cosim:
    driver: bridge
    # No route out: the services talk to each other only.
    internal: true
