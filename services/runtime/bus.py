"""Zenoh on our terms: sessions with explicit endpoints, and the key layout of a run.

Multicast scouting is off so that nothing is found by accident. A secured run (the
default, see access.py and docs/security.md) is a star: the orchestrator's session is the
only listener, each participant is a Zenoh client of it authenticated by user and password
(and by certificate with TLS), and the orchestrator's session routes every message under
its access-control rules. A secured mesh (``--tls DIR --mesh``) and an insecure run
(``--insecure``) are peer to peer: every participant listens too, peers learn each other's
locators by gossip through the orchestrator they connect to, and data flows directly
between participants; in the mesh every link is mutual TLS and every session enforces its
own access rules on what reaches it.
"""

from __future__ import annotations

import json
import re
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from cosim.messages.errors import RuntimeFailure
from cosim.services.runtime.access import TlsFiles

_KEY_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")
ORCHESTRATOR = "orchestrator"


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A tcp endpoint on a port the kernel says is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"


@dataclass(frozen=True)
class Security:
    """How one session of a secured run authenticates, and what it enforces.

    The orchestrator's session has the run's ``dictionary`` (every user and password) and
    its ``acl``; a participant's has only its own user and password. ``tls`` adds mutual
    TLS: the session then speaks tls/ only. ``adminspace`` (read-only) is for a
    participant the orchestrator's latency probe times (netprobe.py); the orchestrator's
    own admin space is always off in a secured run. In a ``mesh`` each session enforces its
    own ``acl`` and none has a password.
    """

    user: str
    password: str
    dictionary: Path | None = None
    acl: dict[str, Any] | None = None
    tls: TlsFiles | None = None
    adminspace: bool = False
    connect_timeout: float = 10.0
    # a secured mesh: every session a peer, identified by its certificate alone (no
    # user-password step: see access.py), ``tls`` required
    mesh: bool = False

    def __post_init__(self) -> None:
        if self.mesh and self.tls is None:
            raise ValueError("a secured mesh needs TLS: its sessions are known by their "
                             "certificates")


def _insert(config: zenoh.Config, key: str, value: Any) -> None:
    config.insert_json5(key, json.dumps(value))


def session_config(listen: list[str], connect: list[str],
                   security: Security | None = None) -> zenoh.Config:
    config = zenoh.Config()
    _insert(config, "scouting/multicast/enabled", False)
    _insert(config, "listen/endpoints", listen)
    _insert(config, "connect/endpoints", connect)
    if security is None:
        _insert(config, "mode", "peer")
        # Read-only admin space: the orchestrator's latency probe (orchestrator/netprobe.py)
        # times round trips to it, answered by Zenoh's own threads, not the step loop.
        _insert(config, "adminspace/enabled", True)
        return config
    listener = bool(listen)
    # In the star the participants are clients: they accept no connection, so they need
    # nobody's password, and everything they send passes the orchestrator's rules. In the
    # mesh a participant listens for its peers and enforces its own rules.
    _insert(config, "mode", "peer" if listener else "client")
    _insert(config, "adminspace/enabled", security.adminspace)
    if not security.mesh:
        _insert(config, "transport/auth/usrpwd/user", security.user)
        _insert(config, "transport/auth/usrpwd/password", security.password)
        if security.dictionary is not None:
            _insert(config, "transport/auth/usrpwd/dictionary_file", str(security.dictionary))
    if security.acl is not None:
        _insert(config, "access_control", security.acl)
    if connect:
        # Wait for the orchestrator up to the timeout (it may start later), retrying often.
        _insert(config, "connect/timeout_ms", int(security.connect_timeout * 1000))
        _insert(config, "connect/exit_on_failure", True)
        _insert(config, "connect/retry", {"period_init_ms": 50, "period_max_ms": 500,
                                          "period_increase_factor": 2})
    if security.mesh and listener:
        # Peers learn each other's locators from the orchestrator and link directly.
        _insert(config, "scouting/gossip/enabled", True)
    tls = security.tls
    if tls is not None:
        _insert(config, "transport/link/protocols", ["tls"])
        _insert(config, "transport/link/tls/root_ca_certificate", str(tls.ca))
        _insert(config, "transport/link/tls/enable_mtls", True)
        # A mesh session both accepts links and makes them (to the peers it hears of).
        sides = ("listen", "connect") if security.mesh else (
            ("listen",) if listener else ("connect",))
        for side in sides:
            _insert(config, f"transport/link/tls/{side}_certificate", str(tls.cert))
            _insert(config, f"transport/link/tls/{side}_private_key", str(tls.key))
    return config


def tls_endpoint(endpoint: str) -> str:
    """The same host and port over tls/ (``tcp/127.0.0.1:7447`` -> ``tls/127.0.0.1:7447``)."""
    proto, _, address = endpoint.partition("/")
    return f"tls/{address}" if proto == "tcp" else endpoint


class BusError(RuntimeFailure):
    """A Zenoh session could not be opened (a bad or busy endpoint, usually)."""


def open_session(listen: list[str], connect: list[str],
                 security: Security | None = None) -> zenoh.Session:
    zenoh.try_init_log_from_env()
    try:
        return zenoh.open(session_config(listen, connect, security))
    except zenoh.ZError as err:
        # Zenoh's message ends with the Rust source location; the user needs the endpoints.
        reason = str(err).split(" at /")[0]
        hint = "endpoints look like tcp/127.0.0.1:7447"
        if security is not None and not listen:
            hint = (f"waited {security.connect_timeout:g} s: is the orchestrator listening "
                    "there, and are these this run's credentials"
                    + (" and certificates" if security.tls else "") + "?")
        raise BusError(f"cannot open a Zenoh session listening on {listen or 'nothing'} and "
                       f"connecting to {connect or 'nothing'}: {reason} ({hint})") from None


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
        self.warmup_all = f"{base}/warmup/*"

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

    def delivered(self) -> str:
        """The orchestrator's answer that everything a participant sent before has arrived."""
        return f"{self.base}/svc/{ORCHESTRATOR}/delivered"

    def status(self, participant: str) -> str:
        return f"{self.base}/status/{participant}"

    def warmup(self, participant: str) -> str:
        """Where a real-time participant's start-up puts go (node.py, _warm_up_transport)."""
        return f"{self.base}/warmup/{participant}"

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
