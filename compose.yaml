# docker compose deployment of one experiment: the orchestrator (`cosim run --external`) and
# each participant (`cosim serve`) in its own container, on one private network with no way
# out (internal), explicit Zenoh endpoints and multicast scouting off (it does not cross
# containers). The run is secured (docs/security.md): the orchestrator writes the run's
# credentials into the shared run folder (runs/RUN_NAME/access/NAME.json, mode 0600), each
# participant waits for its own file there and joins as a Zenoh client of the orchestrator,
# whose session authenticates it and routes everything under the run's access rules.
#   docker compose up --abort-on-container-exit --exit-code-from orchestrator
#   CONTROLLER=pd docker compose up ...                 (swap the control law)
#   EXPERIMENT=experiments/gp_online.toml docker compose --profile gp up ...
#   docker/make-test-ca.sh runs/tls plant controller &&                  (mutual TLS)
#   COSIM_RUN_ARGS="--tls runs/tls" COSIM_SERVE_ARGS="--tls runs/tls" docker compose up ...
#   EXPERIMENT=experiments/motor_arm2.toml PLANT=arm \
#   COSIM_RUN_ARGS='--set placement.arm=["plant","motor"]' docker compose up ...
#                         (one container per [placement] group: the arm group's plant and
#                          motor FMU share the plant container, the controller has its own)
# Variables: EXPERIMENT (path under /opt/cosim, default experiments/quickstart.toml),
# CONTROLLER (law, default: the experiment's), COSIM_RUN_ARGS (more `cosim run` options,
# e.g. "--set links.command.delay=3"), COSIM_SERVE_ARGS (more `cosim serve` options),
# RUN_NAME (run folder under RUNS_DIR, default compose), EXPERIMENTS_DIR and RUNS_DIR (host
# folders mounted, default ./experiments and ./runs), HUMAN / GP / FMU (participant names
# of the optional profiles), PLANT and CONTROLLER_NAME (what the plant and controller
# containers serve: a participant or a [placement] group; default plant and controller),
# COSIM_IMAGE, BASE_IMAGE, COSIM_USER (uid:gid the services run
# as: one user for all, so each can read its 0600 credentials file).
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

# A participant: `cosim serve NAME` against the orchestrator with the run's credentials for
# NAME, then it lingers (docker/linger.sh) so that its exit does not stop the orchestrator
# before the run folder is written.
x-participant: &participant
  <<: *cosim
  depends_on: [orchestrator]
  entrypoint: ["/opt/cosim/docker/linger.sh", "cosim"]
  environment:
    EXPERIMENT: ${EXPERIMENT:-experiments/quickstart.toml}

services:
  orchestrator:
    <<: *cosim
    # `docker compose` stopping the run (Ctrl-C, another container gone) is a Ctrl-C to
    # cosim: it aborts the participants and still writes the run folder.
    stop_signal: SIGINT
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        set -f; exec cosim run "$$EXPERIMENT" --external --listen "$$COSIM_LISTEN"
        --out "runs/$$RUN_NAME" --force $${CONTROLLER:+--set participants.controller.law=$$CONTROLLER}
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
      serve ${PLANT:-plant} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ORCHESTRATOR:-tcp/orchestrator:7447}
      --credentials runs/${RUN_NAME:-compose}/access/${PLANT:-plant}.json ${COSIM_SERVE_ARGS:-}

  controller:
    <<: *participant
    command: >-
      serve ${CONTROLLER_NAME:-controller} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ORCHESTRATOR:-tcp/orchestrator:7447}
      --credentials runs/${RUN_NAME:-compose}/access/${CONTROLLER_NAME:-controller}.json
      ${COSIM_SERVE_ARGS:-}

  # Optional participants, for experiments that have them: --profile human|gp|fmu.
  human:
    <<: *participant
    profiles: [human]
    command: >-
      serve ${HUMAN:-human} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ORCHESTRATOR:-tcp/orchestrator:7447}
      --credentials runs/${RUN_NAME:-compose}/access/${HUMAN:-human}.json ${COSIM_SERVE_ARGS:-}

  gp:
    <<: *participant
    profiles: [gp]
    command: >-
      serve ${GP:-gp} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ORCHESTRATOR:-tcp/orchestrator:7447}
      --credentials runs/${RUN_NAME:-compose}/access/${GP:-gp}.json ${COSIM_SERVE_ARGS:-}

  fmu:
    <<: *participant
    profiles: [fmu]
    command: >-
      serve ${FMU:-motor} --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect ${COSIM_ORCHESTRATOR:-tcp/orchestrator:7447}
      --credentials runs/${RUN_NAME:-compose}/access/${FMU:-motor}.json ${COSIM_SERVE_ARGS:-}

networks:
  cosim:
    driver: bridge
    # No route out: the services talk to each other only.
    internal: true
