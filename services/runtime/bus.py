"""Zenoh on our terms: peer sessions with explicit endpoints, and the key layout of a run.

Multicast scouting is off so that nothing is found by accident; peers still learn each
other's locators by gossip through the endpoint they connect to, so data flows directly
between participants and not through the orchestrator.
"""

from __future__ import annotations

import json
import re
import socket

import zenoh

_KEY_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")
ORCHESTRATOR = "orchestrator"


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A tcp endpoint on a port the kernel says is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"


def session_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    # Read-only admin space: the orchestrator's latency probe (orchestrator/netprobe.py)
    # times round trips to it, answered by Zenoh's own threads, not the step loop.
    config.insert_json5("adminspace/enabled", "true")
    return config


class BusError(RuntimeError):
    """A Zenoh session could not be opened (a bad or busy endpoint, usually)."""


def open_session(listen: list[str], connect: list[str]) -> zenoh.Session:
    zenoh.try_init_log_from_env()
    try:
        return zenoh.open(session_config(listen, connect))
    except zenoh.ZError as err:
        # Zenoh's message ends with the Rust source location; the user needs the endpoints.
        reason = str(err).split(" at /")[0]
        raise BusError(f"cannot open a Zenoh session listening on {listen or 'nothing'} and "
                       f"connecting to {connect or 'nothing'}: {reason} (endpoints look like "
                       "tcp/127.0.0.1:7447)") from None


def check_key_chunk(value: str, what: str) -> str:
    if not _KEY_CHUNK.match(value):
        raise ValueError(f"{what} {value!r} may only use letters, digits, '_', '-' and '.'")
    return value


class Keys:
    """Key expressions of one run; the run id in every key isolates concurrent runs."""

    def __init__(self, run_id: str) -> None:
        self.run_id = check_key_chunk(run_id, "run id")
        base = f"cosim/{run_id}"
        self.base = base
        self.up_all = f"{base}/ctl/up/*"
        self.alive_all = f"{base}/alive/*"
        self.status_all = f"{base}/status/*"

    def inbox(self, consumer: str) -> str:
        """Everything addressed to one participant: its inputs' data and its control."""
        return f"{self.base}/to/{consumer}/**"

    def data(self, consumer: str, producer: str, port: str) -> str:
        return f"{self.base}/to/{consumer}/data/{producer}/{port}"

    def control(self, consumer: str) -> str:
        return f"{self.base}/to/{consumer}/ctl"

    def up(self, participant: str) -> str:
        return f"{self.base}/ctl/up/{participant}"

    def alive(self, participant: str) -> str:
        return f"{self.base}/alive/{participant}"

    def query(self, participant: str, name: str) -> str:
        """A request/reply service a participant offers (see Participant.queries)."""
        return f"{self.base}/svc/{participant}/{name}"

    def status(self, participant: str) -> str:
        return f"{self.base}/status/{participant}"

    @staticmethod
    def lobby(run_id: str, participant: str) -> str:
        return f"cosim/lobby/{run_id}/{participant}"


RELIABLE = zenoh.Reliability.RELIABLE
BLOCK = zenoh.CongestionControl.BLOCK


def declare_reliable_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    # Lock-step waits for every message it needs: a dropped one would stall the run, so
    # publishers block on congestion instead of dropping.
    # (express=True, sending without batching, measured slower here: 1,900 vs 2,750 steps/s.)
    return session.declare_publisher(key, congestion_control=BLOCK, reliability=RELIABLE)
