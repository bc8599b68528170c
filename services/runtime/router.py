"""`cosim router`: a Zenoh router from the project's own image, the rendezvous of a deployment."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading

import zenoh

log = logging.getLogger("cosim.router")


def router_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """Router mode on explicit endpoints; multicast scouting off as for every cosim session.

    Gossip stays on so that peers connected here learn each other's locators and open
    direct links: the router brings them together but need not carry their data.
    """
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "true")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return config


def run_router(listen: list[str], connect: list[str], stop: threading.Event | None = None) -> int:
    """Route until SIGTERM or SIGINT (or ``stop`` is set); returns the exit code."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        # `docker stop` sends SIGTERM: close the session cleanly and exit 0.
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    zenoh.try_init_log_from_env()
    try:
        session = zenoh.open(router_config(listen, connect))
    except zenoh.ZError as err:
        print(f"error: the Zenoh router could not start on {', '.join(listen)}: {err}",
              file=sys.stderr)
        return 1
    try:
        print(f"cosim router {session.info.zid()} listening on {', '.join(listen)}"
              + (f", connecting to {', '.join(connect)}" if connect else ""),
              file=sys.stderr, flush=True)
        while not stop.wait(5.0):
            log.debug("router: %d peers, %d routers", len(list(session.info.peers_zid())),
                      len(list(session.info.routers_zid())))
    finally:
        session.close()
    return 0


def cli(args: argparse.Namespace) -> int:
    """The `cosim router` subcommand (arguments: listen and connect, both lists)."""
    return run_router(args.listen or ["tcp/127.0.0.1:7447"], args.connect or [])
