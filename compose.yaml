# docker compose deployment of an experiment: the orchestrator waits for the participants
# (`cosim run --external`), each participant is its own container (`cosim serve`), all on
# one private network with explicit Zenoh endpoints and multicast scouting off.
#   EXPERIMENT=experiments/quickstart.toml docker compose up --abort-on-container-exit
# Swap the controller law with e.g. COSIM_SET="participants.controller.law=pd".
x-cosim: &cosim
  build: .
  image: cosim:latest
  networks: [cosim]
  volumes:
    - ./runs:/opt/cosim/runs

services:
  orchestrator:
    <<: *cosim
    command: >-
      run ${EXPERIMENT:-experiments/quickstart.toml} --external
      --listen tcp/0.0.0.0:7447 --out runs/compose --set ${COSIM_SET:-recording.plot=true}
  plant:
    <<: *cosim
    depends_on: [orchestrator]
    command: >-
      serve plant --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect tcp/orchestrator:7447 --listen tcp/0.0.0.0:7448
  controller:
    <<: *cosim
    depends_on: [orchestrator]
    command: >-
      serve controller --experiment ${EXPERIMENT:-experiments/quickstart.toml}
      --connect tcp/orchestrator:7447 --listen tcp/0.0.0.0:7448

networks:
  cosim:
    driver: bridge
