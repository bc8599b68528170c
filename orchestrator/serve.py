"""`cosim serve`: host one process of an experiment (a participant, or a group) over Zenoh."""

from __future__ import annotations

import dataclasses
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cosim.orchestrator.config import load_experiment, load_experiment_text
from cosim.orchestrator.progress import Progress
from cosim.services.registry import get_kind
from cosim.services.runtime import access, bus
from cosim.services.runtime.experiment import Experiment
from cosim.services.runtime.node import Node, RunAborted, join_run
from cosim.services.runtime.params import ExperimentError
from cosim.services.runtime.participant import Participant


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _watch(node: Node, total: int, stop: threading.Event, quiet: bool) -> None:
    """Step, rate and ETA of the served participant, read off the node from this thread."""
    progress = Progress(total, enabled=not quiet)
    seen = -1
    while not stop.wait(0.25):
        if node.last_done > seen:
            seen = node.last_done
            progress(seen)
    progress.finish()


def _await_file(path: Path, timeout: float) -> None:
    """Wait for the orchestrator to write the credentials file (compose starts everyone at
    once); start-up only, nothing to wait on but the file system."""
    deadline = time.monotonic() + timeout
    if not path.exists():
        _say(f"waiting for the credentials file {path}, up to {timeout:g} s")
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.1)


def _builder(exp: Experiment, name: str) -> Callable[[], Participant]:
    """Builds participant ``name`` of ``exp`` when called (inside the node's error handling)."""
    cfg = exp.participants[name]
    kind = get_kind(cfg.kind)
    return lambda: kind.build(cfg.params, exp.context(name))


def mesh_rules(exp: Experiment, run_id: str, process: str,
               adminspace: bool = False) -> dict[str, Any]:
    """The access rules of ``process``'s session in a secured mesh (access.mesh_acl): what
    each process that produces for it may put on its inbox, and whose inbox subscription it
    takes (each process it produces for)."""
    keys = bus.Keys(run_id)
    inbound: dict[str, set[str]] = {}
    consumers: dict[str, str] = {}
    for link in exp.bus_links():
        src, dst = exp.process_of(link.src), exp.process_of(link.dst)
        if dst == process:
            inbound.setdefault(src, set()).add(
                keys.data(exp.lead_of(link.dst), link.src, link.src_port))
        elif src == process:
            consumers[dst] = exp.lead_of(link.dst)
    return access.mesh_acl(run_id, {p: sorted(k) for p, k in inbound.items()}, consumers,
                           adminspace)


def security_of(name: str, credentials: Path | None, tls: Path | None, run_id: str | None,
                timeout: float, mesh: bool = False) -> tuple[bus.Security, str]:
    """The session security of a served participant and the run it may join.

    Raises AccessError naming what is wrong (no credentials, another participant's, another
    run's, a mesh without TLS)."""
    path = credentials or (Path(os.environ[access.CREDENTIALS_ENV])
                           if os.environ.get(access.CREDENTIALS_ENV) else None)
    if path is None:
        raise access.AccessError(
            f"{name}: no credentials: runs are authenticated; give --credentials FILE (the "
            f"orchestrator writes RUN_FOLDER/{access.ACCESS_FOLDER}/{name}.json and prints "
            f"its path) or set {access.CREDENTIALS_ENV}=FILE, or --insecure for a run "
            "started with --insecure")
    _await_file(path, timeout)
    cred = access.Credentials.read(path)
    if cred.name != name:
        raise access.AccessError(f"the credentials file {path} is {cred.name!r}'s, not "
                                 f"{name!r}'s")
    if run_id is not None and cred.run_id != run_id:
        raise access.AccessError(f"the credentials file {path} is for run {cred.run_id!r}, "
                                 f"not --run-id {run_id!r}")
    if mesh and tls is None:
        raise access.AccessError(f"{name}: --mesh needs --tls DIR: in a mesh each process is "
                                 "known by its certificate (docs/security.md)")
    files = access.TlsFiles.from_folder(tls, name) if tls is not None else None
    return bus.Security(cred.user, cred.password, tls=files, adminspace=cred.adminspace,
                        connect_timeout=timeout, mesh=mesh), cred.run_id


def serve(name: str, experiment_path: Path, *, connect: str, listen: str = "tcp/127.0.0.1:0",
          run_id: str | None = None, timeout: float = 60.0, quiet: bool = False,
          credentials: Path | None = None, tls: Path | None = None,
          insecure: bool = False, mesh: bool = False) -> int:
    """`cosim serve`: host one participant of an experiment; returns the exit code.

    It says on stderr what it waits for and which run it joined, shows step progress like
    `cosim run` (not with ``quiet``) and ends with how many steps it completed. Unless
    ``insecure``, it joins as a Zenoh client of the orchestrator with the run's
    credentials (``credentials`` or $COSIM_CREDENTIALS), and with mutual TLS given a
    ``tls`` folder; ``listen`` is then unused (it accepts no connection). With ``mesh``
    (TLS required) it asks to join as a client, then opens a peer session that listens on
    ``listen`` (over tls/) for its neighbours, with the access rules the orchestrator's
    experiment gives it (mesh_rules).
    """
    if mesh and insecure:
        print("error: --mesh and --insecure exclude each other (a mesh is secured: mutual "
              "TLS and access rules on every session)", file=sys.stderr)
        return 2
    try:
        local = load_experiment(experiment_path)
    except ExperimentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    # A name this file does not know may still be a group of the orchestrator's copy (a
    # --set placement): the orchestrator's lobby answers for it then.
    if name in local.participants and local.process_of(name) != name:
        print(f"error: {name!r} is placed in group {local.process_of(name)!r}: serve the "
              f"group (cosim serve {local.process_of(name)})", file=sys.stderr)
        return 2
    try:
        if insecure:
            session = bus.open_session([listen], [connect])
        else:
            security, run_id = security_of(name, credentials, tls, run_id, timeout, mesh)
            if security.tls is not None:
                connect = bus.tls_endpoint(connect)
            # (in a mesh: the lobby's session, a client; its rules come with the experiment)
            session = bus.open_session([], [connect], security)
    except access.AccessError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except bus.BusError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        _say(f"{name}: waiting for the orchestrator at {connect}"
             f"{f' (run {run_id})' if run_id else ''}, up to {timeout:g} s")
        try:
            configure = join_run(session, run_id, name, timeout)
        except RunAborted as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        # The orchestrator's copy wins: it carries --set and --seed; paths resolve here.
        try:
            exp = load_experiment_text(configure.experiment_toml,
                                       base_dir=experiment_path.resolve().parent,
                                       source=f"{experiment_path} (from the orchestrator)")
        except ExperimentError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        members = exp.processes().get(name)
        if members is None:
            print(f"error: the orchestrator's experiment has no process {name!r}",
                  file=sys.stderr)
            return 2
        if mesh and not insecure:
            session.close()
            session = None
            rules = mesh_rules(exp, configure.run_id, name, security.adminspace)
            try:
                session = bus.open_session([bus.tls_endpoint(listen)], [connect],
                                           dataclasses.replace(security, acl=rules))
            except bus.BusError as err:
                print(f"error: {err}", file=sys.stderr)
                return 2
        node = Node(session, exp, configure.run_id, name,
                    builds={member: _builder(exp, member) for member in members})
        _say(f"{name}: joined run {configure.run_id} ({exp.steps} steps)")
        stop = threading.Event()
        watcher = threading.Thread(target=_watch, args=(node, exp.steps, stop, quiet),
                                   daemon=True)
        watcher.start()
        try:
            code = node.run()
        finally:
            stop.set()
            watcher.join(timeout=2.0)
        _say(f"{name}: {node.last_done + 1}/{exp.steps} steps completed, exit code {code}")
        return code
    finally:
        if session is not None:
            session.close()
