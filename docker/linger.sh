#!/bin/sh
# Runs a participant ("$@"), then stays up to COSIM_LINGER seconds with its exit code.
# Under `docker compose up --abort-on-container-exit` the first container to exit stops all
# the others: a participant that finished (or failed) must not stop the orchestrator before
# it has seen that and written the run folder. The orchestrator exiting ends the linger.
"$@"
code=$?
echo "participant exited with code $code; lingering until the orchestrator is done" >&2
trap 'exit "$code"' INT TERM
sleep "${COSIM_LINGER:-60}" &
wait $!
exit "$code"
