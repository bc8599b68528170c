# Real network latency on the controller's link: a `tc` queueing discipline on its
# interface shapes every packet it sends (egress), so its round trip to every other
# container grows. The run records each participant's measured round trip
# (summary.json: participants.NAME.net_rtt_*).
#   TC_QDISC="netem delay 5ms 1ms loss 0.5%" docker compose -f compose.yaml \
#     -f compose.netem.yaml up --abort-on-container-exit --exit-code-from orchestrator
# netem needs the host kernel's sch_netem; where it is missing, a rate limit is real latency
# too (serialisation): TC_QDISC="tbf rate 256kbit burst 1600 latency 500ms".
services:
  controller:
    cap_add: [NET_ADMIN]
    environment:
      TC_QDISC: ${TC_QDISC:-netem delay 5ms}
      TC_DEV: ${TC_DEV:-eth0}
    # tc needs root in the container whatever COSIM_USER says.
    user: "0:0"
    entrypoint:
      - /bin/sh
      - -c
      - >-
        tc qdisc add dev "$$TC_DEV" root $$TC_QDISC
        && echo "tc on $$TC_DEV: $$TC_QDISC" >&2
        && exec /opt/cosim/docker/linger.sh cosim "$$@"
      - tc
