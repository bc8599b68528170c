"""Reference exchanges (raw Zenoh round trips, a HELICS closed loop) for `cosim bench lockstep`."""

from __future__ import annotations

import collections
import contextlib
import importlib.util
import json
import math
import os
import queue
import random
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any, Literal

__all__ = ["zenoh_roundtrip", "helics_exchange", "helics_shape"]

# Every frame on the wire is: one tag byte, the step as uint32 little endian, the payload.
_HEADER = struct.Struct("<cI")
_TAG_PROBE = b"P"  # plant -> controller, start-up handshake
_TAG_ACK = b"A"  # controller -> plant, answer to a probe
_TAG_DATA = b"D"  # plant -> controller, step k
_TAG_REPLY = b"R"  # controller -> plant, reply to step k

_PROBE_PERIOD_S = 0.02
_STDERR_TAIL = 4000
_STDOUT_TAIL_LINES = 12  # HELICS logs to stdout: a failure shows the child's last lines there
_EXIT_GRACE_S = 5.0
# How long a run may go without finishing before it counts as hung: a hang guard that a loaded
# machine's start-up (process spawn, imports, HELICS connection) must never reach, not a limit.
_HANG_GUARD_S = 600.0
_DT = 1e-3  # HELICS step length in simulated seconds: step k happens at t = k * dt
# The checkout holding the benchmarks package: the role processes import it from there.
CHECKOUT = Path(__file__).resolve().parents[1]

ReceiveMode = Literal["queue", "fifo"]
HelicsCore = Literal["zmq", "zmq_ss", "tcp", "tcp_ss"]
_HELICS_CORES: tuple[str, ...] = ("zmq", "zmq_ss", "tcp", "tcp_ss")


# ---------------------------------------------------------------------------------------------
# parent side: child processes, their control pipes and their cleanup
# ---------------------------------------------------------------------------------------------


class _Child:
    """One role process: stdin for commands, stdout lines for events, stderr to a temp file."""

    def __init__(self, role: str, args: Sequence[str], events: queue.Queue[tuple[str, str | None]],
                 label: str | None = None):
        self.role = label or role  # several children of one role are told apart by label
        self._stderr: IO[bytes] = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "benchmarks.baselines", role, *args],
            cwd=CHECKOUT,
            env=_child_environment(),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
            start_new_session=True,  # the parent alone decides when a child ends
        )
        self.pid = self.proc.pid
        self._stdout_tail: collections.deque[str] = collections.deque(maxlen=_STDOUT_TAIL_LINES)
        self._reader = threading.Thread(
            target=self._pump, args=(events,), name=f"baseline-{self.role}-stdout", daemon=True
        )
        self._reader.start()

    def _pump(self, events: queue.Queue[tuple[str, str | None]]) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._stdout_tail.append(line.rstrip("\n"))
            events.put((self.role, line.rstrip("\n")))
        events.put((self.role, None))

    def send(self, line: str) -> None:
        """Write one command line to the child (ignored when the child is already gone)."""
        assert self.proc.stdin is not None
        with contextlib.suppress(BrokenPipeError, OSError, ValueError):
            self.proc.stdin.write(line + "\n")
            self.proc.stdin.flush()

    def stderr_tail(self) -> str:
        """The last few thousand characters the child wrote to stderr."""
        try:
            self._stderr.flush()
            size = self._stderr.seek(0, os.SEEK_END)
            self._stderr.seek(max(0, size - _STDERR_TAIL))
            return self._stderr.read().decode("utf-8", "replace").strip()
        except (OSError, ValueError):
            return "<stderr unavailable>"

    def describe_failure(self, what: str) -> str:
        """A message naming the child, its exit status and its stderr tail."""
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=_EXIT_GRACE_S)
        code = self.proc.poll()
        status = "still running" if code is None else f"exit status {code}"
        tail = self.stderr_tail() or "<no stderr output>"
        stdout = "\n".join(self._stdout_tail) or "<no stdout output>"
        return (f"{self.role} (pid {self.pid}) {what} ({status}); stdout tail:\n{stdout}\n"
                f"stderr tail:\n{tail}")

    def stop(self) -> None:
        """End the child by its pid: close stdin, terminate, wait, kill as a last resort."""
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.terminate()
            try:
                self.proc.wait(timeout=_EXIT_GRACE_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    self.proc.kill()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.proc.wait(timeout=_EXIT_GRACE_S)
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdout is not None:
                self.proc.stdout.close()
        self._reader.join(timeout=1.0)
        with contextlib.suppress(OSError):
            self._stderr.close()


def _child_environment() -> dict[str, str]:
    """This process's environment with the checkout first on PYTHONPATH."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(CHECKOUT), *filter(None, [env.get("PYTHONPATH")])]
    )
    return env


class _Group:
    """The role processes of one benchmark run and the event queue their stdout feeds."""

    def __init__(self, deadline_s: float):
        self.events: queue.Queue[tuple[str, str | None]] = queue.Queue()
        self.children: dict[str, _Child] = {}
        self._deadline = time.monotonic() + deadline_s
        self._pending: list[tuple[str, str]] = []
        self._ended: set[str] = set()

    @property
    def pids(self) -> list[int]:
        return [child.pid for child in self.children.values()]

    def start(self, role: str, args: Sequence[str], payload: bytes,
              label: str | None = None) -> _Child:
        child = _Child(role, args, self.events, label)
        self.children[child.role] = child
        child.send(payload.hex())
        return child

    def expect(self, role: str, keyword: str) -> list[str]:
        """Block until ``role`` prints a line starting with ``keyword``; return its fields."""
        for i, (who, line) in enumerate(self._pending):
            if who == role and line.split(" ", 1)[0] == keyword:
                del self._pending[i]
                return line.split()[1:]
        while True:
            if role in self._ended:
                raise self._failure(role, f"exited before {keyword}")
            remaining = self._deadline - time.monotonic()
            if remaining <= 0:
                raise self._failure(role, f"sent no {keyword} in time")
            try:
                who, line = self.events.get(timeout=remaining)
            except queue.Empty:
                continue
            if line is None:
                self._ended.add(who)
                if who != role:  # another child ended: fine if it ended well
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        self.children[who].proc.wait(timeout=_EXIT_GRACE_S)
                    if self.children[who].proc.returncode not in (0, None):
                        raise self._failure(who, f"exited while waiting for {role} {keyword}")
                continue
            if line.startswith("FAIL"):
                raise self._failure(who, line)
            if who == role and line.split(" ", 1)[0] == keyword:
                return line.split()[1:]
            self._pending.append((who, line))

    def _failure(self, role: str, what: str) -> RuntimeError:
        """A RuntimeError naming the failing child, plus what its peers reported meanwhile."""
        message = self.children[role].describe_failure(what)
        # A failure in one child usually makes the others fail too: name their first words.
        others: list[str] = []
        deadline = time.monotonic() + 1.0
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                who, line = self.events.get(timeout=remaining)
            except queue.Empty:
                break
            if line is not None and line.startswith("FAIL") and who != role:
                others.append(f"{who} (pid {self.children[who].pid}): {line}")
        return RuntimeError("\n".join([message, *others]))

    def wait_all(self) -> None:
        """Wait for every child to exit on its own; a non-zero status is a failure."""
        for child in self.children.values():
            remaining = max(0.1, self._deadline - time.monotonic())
            try:
                code = child.proc.wait(timeout=remaining)
            except subprocess.TimeoutExpired as exc:
                raise RuntimeError(child.describe_failure("did not exit after the run")) from exc
            if code != 0:
                raise RuntimeError(child.describe_failure("failed"))

    def stop_all(self) -> None:
        errors: list[BaseException] = []
        for child in reversed(list(self.children.values())):
            try:
                child.stop()
            except BaseException as exc:  # keep stopping the others, then re-raise
                errors.append(exc)
        if errors:
            raise errors[0]


def _run_group(
    steps: int,
    payload: bytes,
    body: Callable[[_Group], float],
    on_pids: Callable[[list[int]], Any] | None = None,
) -> float:
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive int, got {steps!r}")
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise TypeError(f"payload must be bytes, got {type(payload).__name__}")
    group = _Group(deadline_s=_HANG_GUARD_S + 0.02 * steps)
    try:
        rate = body(group)
    finally:
        if on_pids is not None:
            on_pids(group.pids)
        group.stop_all()
    if not (rate > 0 and math.isfinite(rate)):
        raise RuntimeError(f"measured a non-positive or non-finite rate: {rate!r}")
    return rate


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _ephemeral_low() -> int:
    """The lowest port the kernel hands out for outgoing connections (Linux: 32768)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _free_helics_ports(federates: int) -> int:
    """The first port of a free loopback block for a HELICS zmq broker and its federates.

    The broker binds p and p + 1 and hands each federate's core ports above them (p + 2, …),
    so the whole block must be free, and stay free: it is taken below the kernel's ephemeral
    range (as HELICS's own default, 23404, is), because an outgoing connection of any process
    can take an ephemeral port between our check and the core's bind ("Unable to bind zmq pull
    socket"; seen with 16 federates). The start is random so that two benches rarely meet.
    """
    size = 8 + 4 * federates
    top = _ephemeral_low() - size
    rng = random.Random()
    for _ in range(256):
        port = rng.randrange(max(1024, top - 8000), top)
        if all(_bindable(port + i) for i in range(size)):
            return port
    raise RuntimeError(f"found no block of {size} free loopback ports below {top + size}")


def _bindable(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


# ---------------------------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------------------------


def zenoh_roundtrip(
    steps: int,
    payload: bytes,
    *,
    receive: ReceiveMode = "fifo",
    express: bool = False,
    on_pids: Callable[[list[int]], Any] | None = None,
    tls: Path | None = None,
) -> float:
    """Raw zenoh-python publish/subscribe round trips per second between two peer PROCESSES.

    The plant process listens on a free loopback TCP port and the controller connects to it
    (peer mode, multicast scouting off). The plant publishes the payload, the controller
    answers with a same-size reply and the plant waits for that reply: one round trip. Both
    sides check every frame (tag, step number, payload bytes) and fail loudly on a mismatch.
    ``receive`` picks how both sides receive: "fifo" (blocking ``recv()`` on the default FIFO
    handler; the default, as it measured faster here) or "queue" (a callback subscriber
    pushing into a ``queue.SimpleQueue`` and a blocking ``get()`` on the main thread, as the
    cosim runtime does). Publishers are reliable with congestion control BLOCK; ``express``
    turns batching off. A probe handshake precedes the timed exchange, which alone is timed.
    ``on_pids`` is called with the child pids just before they are cleaned up. With ``tls``
    (a folder laid out as docker/make-test-ca.sh writes it, with ``plant`` and
    ``controller`` certificates) the link is mutual TLS instead of TCP, as in a secured mesh.
    """
    if receive not in ("queue", "fifo"):
        raise ValueError(f"receive must be 'queue' or 'fifo', got {receive!r}")
    port = _free_port()
    data = bytes(payload)
    mode_args = [receive, "1" if express else "0", str(tls) if tls is not None else ""]

    def body(group: _Group) -> float:
        key = f"cosim/bench/{os.getpid()}/{port}"
        group.start("zenoh-plant", [str(port), key, str(steps), *mode_args], data)
        group.expect("zenoh-plant", "READY")  # listening: the controller can connect now
        group.start("zenoh-controller", [str(port), key, str(steps), *mode_args], data)
        (elapsed,) = group.expect("zenoh-plant", "RESULT")
        group.expect("zenoh-controller", "DONE")
        for child in group.children.values():
            child.send("quit")
        group.wait_all()
        return steps / float(elapsed)

    return _run_group(steps, data, body, on_pids)


def _require_helics() -> None:
    """Raise ImportError here, in the caller, when the optional extra is missing.

    Only the federate processes import helics: loaded before pinocchio in one process, it
    makes pinocchio's model loading fail with std::bad_cast (the bench runs the arm
    in-process in this very process).
    """
    try:
        found = importlib.util.find_spec("helics") is not None
    except ValueError:  # sys.modules["helics"] is None: importing helics is blocked
        found = False
    if not found:
        raise ImportError("No module named 'helics'", name="helics")


def helics_exchange(
    steps: int,
    payload: bytes,
    *,
    core: HelicsCore = "zmq",
    on_pids: Callable[[list[int]], Any] | None = None,
) -> float:
    """The same two-participant exchange in HELICS, in steps per second.

    Three processes: a broker on a free block of loopback ports (not the default port, so two
    benches can coexist; see ``_free_helics_ports``) and two value federates
    with raw (bytes) publications. Step k happens at t_k = k * dt, k = 1 .. steps: the plant
    publishes its payload at t_k; the controller, whose grant of t_k waits until the plant has
    left t_k (flag wait_for_current_time_update), reads it at t_k and publishes a same-size
    reply at t_k; the plant reads that reply on its grant of t_{k+1}, which HELICS gives only
    once the controller has left t_k. So each step is plant -> controller -> plant, as in the
    cosim lock-step with a zero-delay link into a feedthrough controller. Both federates check
    every value (tag, step, payload bytes). Only the time loop is timed. ``core`` is the HELICS
    core type; ``on_pids`` is called with the child pids just before they are cleaned up.
    """
    _require_helics()
    if core not in _HELICS_CORES:
        raise ValueError(f"core must be one of {', '.join(_HELICS_CORES)}, got {core!r}")
    port = _free_helics_ports(2)
    data = bytes(payload)

    def body(group: _Group) -> float:
        group.start("helics-broker", [str(port), core], data)
        group.expect("helics-broker", "READY")
        group.start("helics-plant", [str(port), core, str(steps)], data)
        group.start("helics-controller", [str(port), core, str(steps)], data)
        (elapsed,) = group.expect("helics-plant", "RESULT")
        group.expect("helics-controller", "DONE")
        group.expect("helics-broker", "DONE")
        group.wait_all()
        return steps / float(elapsed)

    return _run_group(steps, data, body, on_pids)


Shape = Literal["chain", "star"]


def shape_links(shape: Shape, n: int) -> dict[str, list[str]]:
    """Who reads whom in a shape of ``n`` participants: ``hub`` and relays ``r1`` … ``r{n-1}``.

    A chain is the loop hub -> r1 -> ... -> r{n-1} -> hub; a star is hub -> ri -> hub for
    every relay. The same shapes as the cosim experiments of `cosim bench scale`.
    """
    if shape not in ("chain", "star"):
        raise ValueError(f"shape must be 'chain' or 'star', got {shape!r}")
    if not isinstance(n, int) or n < 2:
        raise ValueError(f"a shape needs n >= 2 participants, got {n!r}")
    relays = [f"r{i}" for i in range(1, n)]
    if shape == "chain":
        sources = {"hub": [relays[-1]], relays[0]: ["hub"]}
        sources.update({r: [relays[i - 1]] for i, r in enumerate(relays) if i > 0})
    else:
        sources = {"hub": relays, **{r: ["hub"] for r in relays}}
    return sources


def helics_shape(
    shape: Shape,
    n: int,
    delay: int,
    steps: int,
    payload: bytes,
    *,
    core: HelicsCore = "zmq",
    on_pids: Callable[[list[int]], Any] | None = None,
) -> float:
    """Steps per second of a chain or star of ``n`` HELICS value federates (plus a broker).

    Step k is at t_k = k * dt. The hub publishes the payload at every step; each relay
    forwards what it reads. ``delay`` 0: relay i of a chain works at t_k + i * dt / n (a
    HELICS time offset), every relay of a star at t_k + dt / n, so each is granted its time
    only once its source has left step k: it reads its source's step k, and the hub reads
    its sources' step k - 1 at t_k; a step is a sequence of hops, as in cosim with zero-delay
    links (HELICS allows the flag wait_for_current_time_update, which helics_exchange uses,
    on one federate only). ``delay`` 1: no offsets, so the federates step together, each
    reading at t_k the newest value, its source's step k - 1 or already its step k (HELICS
    leaves it open without an offset): a delay of at most one step. Every federate checks
    the step and payload of every value it reads. The hub's time loop alone is timed.
    """
    _require_helics()
    if core not in _HELICS_CORES:
        raise ValueError(f"core must be one of {', '.join(_HELICS_CORES)}, got {core!r}")
    if delay not in (0, 1):
        raise ValueError(f"delay must be 0 or 1 step, got {delay!r}")
    sources = shape_links(shape, n)
    relays = [name for name in sources if name != "hub"]
    offsets = {"hub": 0.0, **{name: (i + 1 if shape == "chain" else 1) * _DT / n
                              for i, name in enumerate(relays)}} if delay == 0 else \
        dict.fromkeys(sources, 0.0)
    port = _free_helics_ports(n)
    data = bytes(payload)

    def body(group: _Group) -> float:
        group.start("helics-broker", [str(port), core, str(n)], data)
        group.expect("helics-broker", "READY")
        for name, reads in sources.items():
            group.start("helics-node", [str(port), core, str(steps), name, str(delay),
                                        ",".join(reads), repr(offsets[name])], data,
                        label=f"helics-{name}")
        (elapsed,) = group.expect("helics-hub", "RESULT")
        for name in sources:
            if name != "hub":
                group.expect(f"helics-{name}", "DONE")
        group.expect("helics-broker", "DONE")
        group.wait_all()
        return steps / float(elapsed)

    return _run_group(steps, data, body, on_pids)


# ---------------------------------------------------------------------------------------------
# child side: the role processes
# ---------------------------------------------------------------------------------------------


class _Control:
    """The child's end of the control pipe: payload on the first stdin line, then commands."""

    def __init__(self) -> None:
        first = sys.stdin.readline()
        if not first:
            raise SystemExit("no payload on stdin")
        self.payload = bytes.fromhex(first.strip())
        self.quit = threading.Event()
        threading.Thread(target=self._watch, name="baseline-stdin", daemon=True).start()

    def _watch(self) -> None:
        for line in sys.stdin:
            if line.strip() == "quit":
                self.quit.set()
                return
        if not self.quit.is_set():
            os._exit(70)  # the parent is gone: do not linger as an orphan

    @staticmethod
    def say(*fields: object) -> None:
        print(*fields, flush=True)


def _frame(tag: bytes, step: int, payload: bytes) -> bytes:
    return _HEADER.pack(tag, step) + payload


def _unframe(frame: bytes) -> tuple[bytes, int, bytes]:
    if len(frame) < _HEADER.size:
        raise RuntimeError(f"short frame of {len(frame)} bytes")
    tag, step = _HEADER.unpack_from(frame)
    return tag, step, frame[_HEADER.size :]


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise RuntimeError(message)


def _zenoh_session(port: int, listen: bool, tls: str = "", name: str = "") -> Any:
    """A peer session on loopback TCP, or with ``tls`` (a test CA folder) mutual TLS with
    ``name``'s certificate."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    endpoint = f'["{"tls" if tls else "tcp"}/127.0.0.1:{port}"]'
    if tls:
        folder = Path(tls)
        conf.insert_json5("transport/link/protocols", '["tls"]')
        conf.insert_json5("transport/link/tls/root_ca_certificate",
                          json.dumps(str(folder / "ca.pem")))
        conf.insert_json5("transport/link/tls/enable_mtls", "true")
        for side in ("listen", "connect"):
            conf.insert_json5(f"transport/link/tls/{side}_certificate",
                              json.dumps(str(folder / name / "cert.pem")))
            conf.insert_json5(f"transport/link/tls/{side}_private_key",
                              json.dumps(str(folder / name / "key.pem")))
    if listen:
        conf.insert_json5("listen/endpoints", endpoint)
        conf.insert_json5("connect/endpoints", "[]")
    else:
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("connect/endpoints", endpoint)
    return zenoh.open(conf)


class _ZenohEnd:
    """Publisher on one key, subscriber on the other, receiving by queue or FIFO handler."""

    def __init__(self, session: Any, pub_key: str, sub_key: str, receive: str, express: bool):
        import zenoh

        self.publisher = session.declare_publisher(
            pub_key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
            express=express,
        )
        if receive == "queue":
            inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
            self.subscriber = session.declare_subscriber(
                sub_key, lambda sample: inbox.put(sample.payload.to_bytes())
            )
            self.recv: Callable[[], bytes] = inbox.get
        elif receive == "fifo":
            self.subscriber = session.declare_subscriber(sub_key)
            fifo = self.subscriber
            self.recv = lambda: fifo.recv().payload.to_bytes()
        else:
            raise ValueError(f"unknown receive mode {receive!r}")
        self.put: Callable[[bytes], None] = self.publisher.put

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.subscriber.undeclare()
        with contextlib.suppress(Exception):
            self.publisher.undeclare()


def _role_zenoh_plant(argv: list[str]) -> None:
    port, key, steps, receive, express = int(argv[0]), argv[1], int(argv[2]), argv[3], argv[4]
    ctl = _Control()
    session = _zenoh_session(port, listen=True, tls=argv[5], name="plant")
    try:
        end = _ZenohEnd(session, f"{key}/y", f"{key}/u", receive, express == "1")
        try:
            ctl.say("READY")
            # Probe handshake: a message published before the remote subscriber is known is
            # lost, so keep probing until the controller answers one probe.
            stop_probing = threading.Event()

            def probe() -> None:
                seq = 0
                while not stop_probing.is_set():
                    end.put(_frame(_TAG_PROBE, seq, b""))
                    seq += 1
                    stop_probing.wait(_PROBE_PERIOD_S)

            prober = threading.Thread(target=probe, name="zenoh-prober", daemon=True)
            prober.start()
            try:
                while _unframe(end.recv())[0] != _TAG_ACK:
                    pass
            finally:
                stop_probing.set()
                prober.join()
            payload = ctl.payload
            frames = [_frame(_TAG_DATA, k, payload) for k in range(steps)]
            recv, put = end.recv, end.put
            start = time.perf_counter()
            for k in range(steps):
                put(frames[k])
                while True:
                    tag, step, body = _unframe(recv())
                    if tag != _TAG_ACK:  # late answers to extra probes are skipped
                        break
                _check(tag == _TAG_REPLY, f"step {k}: expected a reply, got tag {tag!r}")
                _check(step == k, f"step {k}: reply is for step {step}")
                _check(body == payload, f"step {k}: reply payload differs from the sent payload")
            elapsed = time.perf_counter() - start
            ctl.say("RESULT", repr(elapsed))
            ctl.quit.wait()
        finally:
            end.close()
    finally:
        session.close()


def _role_zenoh_controller(argv: list[str]) -> None:
    port, key, steps, receive, express = int(argv[0]), argv[1], int(argv[2]), argv[3], argv[4]
    ctl = _Control()
    session = _zenoh_session(port, listen=False, tls=argv[5], name="controller")
    try:
        end = _ZenohEnd(session, f"{key}/u", f"{key}/y", receive, express == "1")
        try:
            payload = ctl.payload
            recv, put = end.recv, end.put
            k = 0
            while k < steps:
                tag, step, body = _unframe(recv())
                if tag == _TAG_PROBE:
                    put(_frame(_TAG_ACK, step, b""))
                    continue
                _check(tag == _TAG_DATA, f"step {k}: expected data, got tag {tag!r}")
                _check(step == k, f"step {k}: data is for step {step}")
                _check(body == payload, f"step {k}: received payload differs from the sent one")
                put(_frame(_TAG_REPLY, k, body))
                k += 1
            ctl.say("DONE")
            ctl.quit.wait()
        finally:
            end.close()
    finally:
        session.close()


# HELICS's connection patience, for a machine that may be loaded. A zmq core polls the broker
# for about 4 s per try and gives up after --networkretries tries (default 5, so ~24 s), with
# "Unable to connect to broker"; CI once hit that with the broker up and listening. These are
# hang guards for start-up, not part of what is timed: ~150 tries is ~10 minutes.
_HELICS_PATIENCE = "--networkretries=150 --timeout=600s"


def _helics_core_init(port: int) -> str:
    return (
        f"--federates=1 --broker_address=tcp://127.0.0.1 --brokerport={port}"
        f" --local_interface=tcp://127.0.0.1 --useosport --loglevel=warning {_HELICS_PATIENCE}"
    )


def _role_helics_broker(argv: list[str]) -> None:
    import helics as h

    port, core = int(argv[0]), argv[1]
    federates = int(argv[2]) if len(argv) > 2 else 2
    _Control()
    broker = h.helicsCreateBroker(
        core,
        f"cosim_bench_{port}",
        f"-f {federates} --loglevel=warning --local_interface=tcp://127.0.0.1 --port={port}"
        f" {_HELICS_PATIENCE}",
    )
    try:
        _check(h.helicsBrokerIsConnected(broker), "broker did not connect")
        _Control.say("READY")
        h.helicsBrokerWaitForDisconnect(broker, -1)
        _Control.say("DONE")
    finally:
        h.helicsBrokerFree(broker)
        h.helicsCloseLibrary()


def _helics_federate(name: str, port: int, core: str, wait_for_current_time: bool) -> Any:
    import helics as h

    info = h.helicsCreateFederateInfo()
    h.helicsFederateInfoSetCoreTypeFromString(info, core)
    h.helicsFederateInfoSetCoreInitString(info, _helics_core_init(port))
    h.helicsFederateInfoSetTimeProperty(info, h.HELICS_PROPERTY_TIME_PERIOD, _DT)
    if wait_for_current_time:
        h.helicsFederateInfoSetFlagOption(info, h.HELICS_FLAG_WAIT_FOR_CURRENT_TIME_UPDATE, True)
    fed = h.helicsCreateValueFederate(name, info)
    h.helicsFederateInfoFree(info)
    return fed


def _granted(fed: Any, k: int) -> None:
    import helics as h

    want = k * _DT
    got = h.helicsFederateRequestTime(fed, want)
    _check(abs(got - want) < _DT / 4, f"requested t={want:.6f}, granted t={got:.6f}")


def _role_helics_plant(argv: list[str]) -> None:
    import helics as h

    port, core, steps = int(argv[0]), argv[1], int(argv[2])
    ctl = _Control()
    fed = _helics_federate("plant", port, core, wait_for_current_time=False)
    try:
        pub = h.helicsFederateRegisterGlobalPublication(fed, "cosim/y", h.HELICS_DATA_TYPE_RAW, "")
        sub = h.helicsFederateRegisterSubscription(fed, "cosim/u", "")
        h.helicsFederateEnterExecutingMode(fed)
        payload = ctl.payload
        frames = [_frame(_TAG_DATA, k, payload) for k in range(steps + 1)]
        publish, is_updated, get = (
            h.helicsPublicationPublishBytes, h.helicsInputIsUpdated, h.helicsInputGetBytes,
        )
        start = time.perf_counter()
        for k in range(1, steps + 2):
            _granted(fed, k)
            if k > 1:  # the reply of step k-1 must be there before the plant advances to k
                _check(is_updated(sub), f"t_{k}: no reply to step {k - 1}")
                tag, step, body = _unframe(get(sub))
                _check(tag == _TAG_REPLY and step == k - 1, f"t_{k}: got {tag!r} of step {step}")
                _check(body == payload, f"step {k - 1}: reply payload differs from the sent one")
            if k <= steps:
                publish(pub, frames[k])
        elapsed = time.perf_counter() - start
        ctl.say("RESULT", repr(elapsed))
    finally:
        h.helicsFederateDisconnect(fed)
        h.helicsFederateFree(fed)
        h.helicsCloseLibrary()


def _role_helics_controller(argv: list[str]) -> None:
    import helics as h

    port, core, steps = int(argv[0]), argv[1], int(argv[2])
    ctl = _Control()
    # Without this flag HELICS may grant the controller t_k while the plant is still inside
    # t_k, i.e. before the plant's output of step k arrives (the zero-delay link breaks).
    fed = _helics_federate("controller", port, core, wait_for_current_time=True)
    try:
        pub = h.helicsFederateRegisterGlobalPublication(fed, "cosim/u", h.HELICS_DATA_TYPE_RAW, "")
        sub = h.helicsFederateRegisterSubscription(fed, "cosim/y", "")
        h.helicsFederateEnterExecutingMode(fed)
        payload = ctl.payload
        publish, is_updated, get = (
            h.helicsPublicationPublishBytes, h.helicsInputIsUpdated, h.helicsInputGetBytes,
        )
        for k in range(1, steps + 1):
            _granted(fed, k)
            _check(is_updated(sub), f"t_{k}: no plant output of step {k}")
            tag, step, body = _unframe(get(sub))
            _check(tag == _TAG_DATA and step == k, f"t_{k}: got {tag!r} of step {step}")
            _check(body == payload, f"step {k}: received payload differs from the sent one")
            publish(pub, _frame(_TAG_REPLY, k, body))
        ctl.say("DONE")
    finally:
        h.helicsFederateDisconnect(fed)
        h.helicsFederateFree(fed)
        h.helicsCloseLibrary()


def _role_helics_node(argv: list[str]) -> None:
    """One federate of a shape: the hub (name "hub") or a relay; see ``helics_shape``."""
    import helics as h

    port, core, steps, name, delay = int(argv[0]), argv[1], int(argv[2]), argv[3], int(argv[4])
    reads, offset = argv[5].split(","), float(argv[6])
    hub = name == "hub"
    ctl = _Control()
    info = h.helicsCreateFederateInfo()
    h.helicsFederateInfoSetCoreTypeFromString(info, core)
    h.helicsFederateInfoSetCoreInitString(info, _helics_core_init(port))
    h.helicsFederateInfoSetTimeProperty(info, h.HELICS_PROPERTY_TIME_PERIOD, _DT)
    if offset > 0:
        h.helicsFederateInfoSetTimeProperty(info, h.HELICS_PROPERTY_TIME_OFFSET, offset)
    fed = h.helicsCreateValueFederate(name, info)
    h.helicsFederateInfoFree(info)
    try:
        pub = h.helicsFederateRegisterGlobalPublication(fed, f"cosim/{name}",
                                                        h.HELICS_DATA_TYPE_RAW, "")
        subs = [h.helicsFederateRegisterSubscription(fed, f"cosim/{src}", "") for src in reads]
        h.helicsFederateEnterExecutingMode(fed)
        payload = ctl.payload
        publish, get, request = (
            h.helicsPublicationPublishBytes, h.helicsInputGetBytes, h.helicsFederateRequestTime,
        )
        # Which source steps a read at step k may see (see helics_shape): with delay 0 the
        # hub sees k-1 and a relay k exactly; with delay 1 k-1, or k when the source ran ahead.
        oldest = 1 if hub or delay == 1 else 0
        newest = 0 if delay == 1 else oldest
        last = steps + 1 if hub else steps
        tag_out = _TAG_DATA if hub else _TAG_REPLY
        start = time.perf_counter()
        for k in range(1, last + 1):
            want = k * _DT + offset
            got = request(fed, want)
            _check(abs(got - want) < _DT / 1000, f"{name}: requested t={want:.6f}, got {got:.6f}")
            body = payload
            if k - oldest >= 1:
                for src, sub in zip(reads, subs, strict=True):
                    tag, step, body = _unframe(get(sub))
                    _check(k - oldest <= step <= k - newest,
                           f"{name} at step {k}: {src} sent step {step}, expected "
                           f"{k - oldest}" + ("" if newest == oldest else f" or {k}"))
                    _check(body == payload, f"{name} at step {k}: payload from {src} differs")
            if k <= steps:
                publish(pub, _frame(tag_out, k, body))
        elapsed = time.perf_counter() - start
        ctl.say("RESULT", repr(elapsed)) if hub else ctl.say("DONE")
    finally:
        h.helicsFederateDisconnect(fed)
        h.helicsFederateFree(fed)
        h.helicsCloseLibrary()


_ROLES: dict[str, Callable[[list[str]], None]] = {
    "zenoh-plant": _role_zenoh_plant,
    "zenoh-controller": _role_zenoh_controller,
    "helics-broker": _role_helics_broker,
    "helics-plant": _role_helics_plant,
    "helics-controller": _role_helics_controller,
}
_ROLES["helics-node"] = _role_helics_node


def _main(argv: list[str]) -> int:
    if not argv or argv[0] not in _ROLES:
        print(f"usage: python -m benchmarks.baselines {{{','.join(_ROLES)}}} ARGS...",
              file=sys.stderr)
        return 2
    try:
        _ROLES[argv[0]](argv[1:])
    except Exception as exc:
        with contextlib.suppress(Exception):
            print(f"FAIL {type(exc).__name__}: {exc}", flush=True)
        raise
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
