"""Experiment files: TOML parsed once, with every problem reported together, into frozen types.

Decisions not spelled out elsewhere:

- Durations are numbers of seconds for ``dt``/``duration``; a link ``delay`` is either an
  integer number of steps or a string with a unit ("3ms", "250us", "0.01s"), rounded to the
  nearest whole step (half a step rounds up) and the rounding is reported in the resolved
  experiment. Jitter parameters follow the same rule per value.
- Jitter draws are continuous and rounded to the nearest whole step, then clipped at 0, so
  a message is never visible before the link's fixed delay.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cosim import messages
from cosim.services.registry import KindLoadError, get_kind, kind_names
from cosim.services.runtime.experiment import (
    EventConfig,
    Experiment,
    Fault,
    Jitter,
    LinkConfig,
    LinkWindow,
    ParticipantConfig,
    RecordingConfig,
)
from cosim.services.runtime.links import float_fields
from cosim.services.runtime.params import ExperimentError, Problems, TableReader, join
from cosim.services.runtime.participant import BuildContext, Kind

MODES = ("lockstep", "strict", "realtime")
JITTER_DISTRIBUTIONS = ("uniform", "normal", "exponential", "empirical")
FAULT_KINDS = ("crash", "exit", "hang", "busy", "nan", "corrupt")
_UNIT_SECONDS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
_DURATION = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(s|ms|us|µs|ns)\s*$")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")


def parse_duration(value: Any, path: str, problems: Problems) -> float | None:
    """Seconds from "3ms"/"0.5s"/"250us"; None (and a problem) when it is not one."""
    if isinstance(value, str):
        match = _DURATION.match(value)
        if match:
            return float(match.group(1)) * _UNIT_SECONDS[match.group(2)]
    problems.add(path, "expected a duration such as \"3ms\", \"250us\" or \"0.01s\", "
                 f"got {value!r}")
    return None


def _parse_seconds(value: Any, path: str, problems: Problems) -> float:
    """Seconds from a number or a duration string (\"500us\")."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if math.isfinite(value) and value >= 0:
            return float(value)
        problems.add(path, f"must be a finite number of seconds >= 0, got {value!r}")
        return 0.0
    seconds = parse_duration(value, path, problems)
    return 0.0 if seconds is None else seconds


def _steps_value(
    value: Any, path: str, problems: Problems, dt: float, *, integer: bool
) -> tuple[float | None, str]:
    """A step count from a number of steps or a duration string; with a note on rounding."""
    if isinstance(value, bool):
        problems.add(path, f"expected a number of steps or a duration string, got {value!r}")
        return None, ""
    if isinstance(value, (int, float)):
        if integer and not isinstance(value, int):
            problems.add(
                path, f"a delay in steps must be an integer, got {value!r} "
                "(write a duration string such as \"2.5ms\" for seconds)"
            )
            return None, ""
        if not math.isfinite(value) or value < 0:
            problems.add(path, f"must be a finite number >= 0, got {value!r}")
            return None, ""
        return float(value), f"{value} steps"
    seconds = parse_duration(value, path, problems)
    if seconds is None:
        return None, ""
    exact = seconds / dt
    steps = math.floor(exact + 0.5) if integer else exact
    note = f"{value} = {exact:g} steps at dt={dt:g} s"
    if integer and abs(exact - steps) > 1e-9:
        note += f", rounded to {steps} steps"
    return float(steps), note


def _parse_jitter(value: Any, path: str, problems: Problems, dt: float) -> Jitter | None:
    reader = TableReader(value, path, problems)
    dist = reader.string("dist", choices=JITTER_DISTRIBUTIONS)

    def steps(key: str, default: Any = ...) -> float:
        if default is not ... and not reader.has(key):
            reader.raw(key, None)
            return default
        raw = reader.raw(key)
        if raw is None:
            return 0.0
        number, _ = _steps_value(raw, join(path, key), problems, dt, integer=False)
        return number if number is not None else 0.0

    jitter: Jitter | None = None
    if dist == "uniform":
        low, high = steps("low", 0.0), steps("high")
        if high < low:
            problems.add(join(path, "high"), f"must be >= low ({low:g} steps), got {high:g}")
        jitter = Jitter("uniform", (("low", low), ("high", high)))
    elif dist == "normal":
        jitter = Jitter("normal", (("mean", steps("mean")), ("std", steps("std"))))
    elif dist == "exponential":
        jitter = Jitter("exponential", (("mean", steps("mean")),))
    elif dist == "empirical":
        raw = reader.raw("values")
        values: list[float] = []
        if not isinstance(raw, list) or not raw:
            problems.add(join(path, "values"), "expected a non-empty array of delays")
        else:
            for i, item in enumerate(raw):
                number, _ = _steps_value(item, join(join(path, "values"), i), problems, dt,
                                         integer=False)
                if number is not None:
                    values.append(number)
        jitter = Jitter("empirical", values=tuple(values))
    reader.done()
    return jitter


def message_from_table(
    message_type: type, value: Any, path: str, problems: Problems
) -> Any:
    """A message of ``message_type`` from a TOML table of its fields (link initial values)."""
    reader = TableReader(value, path, problems)
    fields = message_type.__dataclass_fields__
    kwargs: dict[str, Any] = {}
    for name in fields:
        raw = reader.raw(name)
        where = join(path, name)
        if raw is None:
            continue
        if name == "names":
            if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
                problems.add(where, "expected an array of strings")
                continue
            kwargs[name] = tuple(raw)
        elif name in ("mode", "site"):
            if not isinstance(raw, str):
                problems.add(where, f"expected a string, got {raw!r}")
                continue
            kwargs[name] = raw
        else:
            if not isinstance(raw, list) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in raw
            ):
                problems.add(where, "expected an array of numbers")
                continue
            kwargs[name] = messages.array(raw)
    reader.done()
    if len(kwargs) != len(fields):
        return None
    candidate = message_type(**kwargs)
    # The codec is the one place that knows each type's rules; reuse it so an initial
    # value is held to exactly the standard of a message arriving on the bus.
    try:
        messages.decode(messages.encode(candidate, run="check", src="experiment"))
    except messages.DecodeError as err:
        problems.add(join(path, err.field.removeprefix("body.")), err.reason)
        return None
    return candidate


def _split_endpoint(value: Any, path: str, problems: Problems) -> tuple[str, str] | None:
    if not isinstance(value, str) or value.count(".") != 1:
        problems.add(path, f"expected \"participant.port\", got {value!r}")
        return None
    participant, port = value.split(".")
    return participant, port


def _parse_participant(
    name: str, table: Any, path: str, problems: Problems, base_dir: Path, dt: float, steps: int,
    seed: int,
) -> ParticipantConfig | None:
    if not _NAME.match(name) or name == "orchestrator":
        problems.add(path, "participant names start with a letter and use letters, digits, "
                     "'-' and '_' ('orchestrator' is reserved)")
    reader = TableReader(table, path, problems)
    kind_name = reader.string("kind")
    period = reader.integer("period", 1, minimum=1)
    fault = reader.custom("fault", _parse_fault, None)
    result = None
    kind = _find_kind(kind_name, join(path, "kind"), problems) if kind_name else None
    if kind is not None:
        ctx = BuildContext(name=name, dt=dt, steps=steps, seed=seed, base_dir=base_dir,
                           period=period)
        before = len(problems)
        params = kind.parse(reader, ctx)
        if len(problems) == before:
            port_table = kind.ports(params)
            if fault is not None and fault.port and fault.port not in port_table.outputs:
                problems.add(join(join(path, "fault"), "port"),
                             f"{name} has no output {fault.port!r}; outputs: "
                             f"{', '.join(port_table.outputs)}")
            result = ParticipantConfig(name, kind_name, period, params, port_table, fault)
    reader.done()
    return result


def _find_kind(name: str, path: str, problems: Problems) -> Kind | None:
    """The kind a participant names; a problem at ``path`` when there is none such."""
    try:
        return get_kind(name)
    except KeyError:
        problems.add(path, f"unknown kind {name!r}; valid kinds: {', '.join(kind_names())}, or "
                     "'package.module:NAME' for a kind of your own (docs/adding-a-kind.md)")
    except KindLoadError as err:
        problems.add(path, str(err))
    return None


def _event_step(reader: TableReader, seconds_key: str, step_key: str, dt: float,
                required: bool) -> int | None:
    """A step from ``seconds_key`` (seconds or "1.5s") or ``step_key`` (a step), one of them."""
    has_time, has_step = reader.has(seconds_key), reader.has(step_key)
    if has_time and has_step:
        reader.raw(seconds_key)
        reader.raw(step_key)
        reader.problems.add(join(reader.path, step_key),
                            f"give {seconds_key} (seconds) or {step_key}, not both")
        return None
    if has_step:
        return reader.integer(step_key, minimum=0)
    if has_time:
        value = reader.raw(seconds_key)
        where = join(reader.path, seconds_key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not (math.isfinite(value) and value >= 0):
                reader.problems.add(where, f"must be a time >= 0 s, got {value!r}")
                return None
            seconds = float(value)
        else:
            seconds = parse_duration(value, where, reader.problems)
            if seconds is None:
                return None
        return math.floor(seconds / dt + 0.5)
    if required:
        reader.problems.add(join(reader.path, seconds_key),
                            f"required key is missing (or give {step_key})")
    return None


def _parse_events(value: Any, participants: Mapping[str, ParticipantConfig],
                  links: Mapping[str, LinkConfig], problems: Problems, dt: float,
                  steps: int) -> tuple[EventConfig, ...]:
    """``[[events]]``: participant parameters set at a step, link windows; all checked here."""
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        problems.add("events", "expected an array of tables ([[events]] ...)")
        return ()
    out: list[EventConfig] = []
    for index, table in enumerate(value):
        path = f"events[{index}]"
        reader = TableReader(table, path, problems)
        step = _event_step(reader, "at", "step", dt, required=True)
        participant = reader.string("participant", "")
        link = reader.string("link", "")
        if step is not None and step >= steps:
            problems.add(join(path, "at" if reader.has("at") else "step"),
                         f"step {step} is outside the run (steps 0..{steps - 1})")
            step = None
        if bool(participant) == bool(link):
            problems.add(path, "name either a participant (with set = {...}) or a link (with "
                         "outage, delay, drop, stuck or noise, and until)")
            reader.raw("set", None)
            for key in ("until", "until_step", "outage", "delay", "drop", "stuck", "noise",
                        "fields"):
                reader.raw(key, None)
            reader.done()
            continue
        if participant:
            event = _participant_event(reader, index, step, participant, participants, steps)
        else:
            event = _link_event(reader, index, step, link, links, dt, steps)
        reader.done()
        if event is not None:
            out.append(event)
    _check_sensor_overlaps(out, problems)
    return tuple(out)


def _check_sensor_overlaps(events: list[EventConfig], problems: Problems) -> None:
    """Stuck and noisy windows of one link must not overlap: which would win is a guess."""
    sensor = [e for e in events if e.window is not None and not e.window.changes_fate]
    for i, a in enumerate(sensor):
        for b in sensor[:i]:
            if a.link == b.link and a.window.first < b.window.until \
                    and b.window.first < a.window.until:
                problems.add(f"events[{a.index}]",
                             f"its window (steps {a.window.first}..{a.window.until - 1}) "
                             f"overlaps the stuck or noisy window of events[{b.index}] "
                             f"(steps {b.window.first}..{b.window.until - 1}) on link "
                             f"{a.link!r}")


def _participant_event(reader: TableReader, index: int, step: int | None, name: str,
                       participants: Mapping[str, ParticipantConfig],
                       steps: int) -> EventConfig | None:
    path = reader.path
    changes = reader.raw("set", None)
    part = participants.get(name)
    if part is None:
        reader.problems.add(join(path, "participant"), f"unknown participant {name!r}; "
                            f"participants: {', '.join(participants) or '(none)'}")
        return None
    if not isinstance(changes, dict) or not changes:
        reader.problems.add(join(path, "set"), "a table of parameters to set, e.g. "
                            "set = { \"link2.mass\" = 4.5 }")
        return None
    settable = part.ports.parameters
    parameters = []
    for key, val in changes.items():
        where = join(join(path, "set"), key)
        if key not in settable:
            reader.problems.add(where, f"{name} has no parameter {key!r} to set; it has: "
                                f"{', '.join(sorted(settable)) or '(none)'}")
            continue
        if not _plain_value(val):
            reader.problems.add(where, f"expected a number, a boolean or a list of numbers "
                                f"({settable[key]}), got {val!r}")
            continue
        parameters.append((key, tuple(val) if isinstance(val, list) else val))
    if step is None or len(parameters) != len(changes):
        return None
    # The participant works at multiples of its period: the change waits for the next one.
    period = part.period
    effective = -(-step // period) * period
    if effective >= steps:
        reader.problems.add(join(path, "at" if reader.has("at") else "step"),
                            f"{name} works every {period} steps; its next step after {step} is "
                            "after the run")
        return None
    return EventConfig(index, effective, participant=name, parameters=tuple(parameters))


def _plain_value(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, (int, float)):
        return math.isfinite(value)
    return (isinstance(value, list) and bool(value)
            and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) for v in value))


def _link_event(reader: TableReader, index: int, step: int | None, name: str,
                links: Mapping[str, LinkConfig], dt: float, steps: int) -> EventConfig | None:
    path = reader.path
    until = _event_step(reader, "until", "until_step", dt, required=True)
    outage = reader.boolean("outage", False)
    delay = None
    if reader.has("delay"):
        value, _ = _steps_value(reader.raw("delay"), join(path, "delay"), reader.problems, dt,
                                integer=True)
        delay = None if value is None else int(value)
    drop = reader.number("drop", None, minimum=0.0, maximum=1.0)
    stuck = reader.boolean("stuck", False)
    noise = reader.number("noise", None, exclusive_minimum=0.0)
    fields = reader.raw("fields", None)
    if sum((outage, delay is not None, drop is not None, stuck, noise is not None)) != 1:
        reader.problems.add(path, "a link event changes one thing: outage = true, delay = ..., "
                            "drop = ..., stuck = true or noise = ...")
        return None
    if name not in links:
        reader.problems.add(join(path, "link"), f"unknown link {name!r}; links: "
                            f"{', '.join(links) or '(none)'}")
        return None
    names: tuple[str, ...] = ()
    if fields is not None:
        checked = _noise_fields(fields, join(path, "fields"), noise is not None, links[name],
                                reader.problems)
        if checked is None:
            return None
        names = checked
    elif noise is not None and not float_fields(links[name].message_type):
        reader.problems.add(join(path, "noise"), f"link {name!r} carries "
                            f"{links[name].message_type.__name__}, which has no float arrays")
        return None
    if step is None or until is None:
        return None
    if not step < until <= steps:
        reader.problems.add(join(path, "until" if reader.has("until") else "until_step"),
                            f"the window must end after it starts (step {step}) and by the end "
                            f"of the run (step {steps}), got step {until}")
        return None
    return EventConfig(index, step, link=name,
                       window=LinkWindow(step, until, outage=outage, delay_steps=delay,
                                         drop=drop, stuck=stuck, noise_std=noise,
                                         noise_fields=names))


def _noise_fields(value: Any, where: str, noisy: bool, link: LinkConfig,
                  problems: Problems) -> tuple[str, ...] | None:
    """``fields = ["q", ...]`` of a noisy window: float-array fields of the link's message."""
    valid = float_fields(link.message_type)
    if not noisy:
        problems.add(where, "fields names what noise = ... touches; this event has no noise")
        return None
    if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
        problems.add(where, f"expected a non-empty list of field names, got {value!r}")
        return None
    bad = False
    for i, field_name in enumerate(value):
        if field_name not in valid:
            problems.add(join(where, i), f"{link.message_type.__name__} has no float field "
                         f"{field_name!r}; its float fields: {', '.join(valid) or '(none)'}")
            bad = True
    if len(set(value)) != len(value):
        problems.add(where, f"a field is named twice: {value!r}")
        bad = True
    return None if bad else tuple(value)


def _parse_fault(value: Any, path: str, problems: Problems) -> Fault | None:
    reader = TableReader(value, path, problems)
    kind = reader.string("kind", choices=FAULT_KINDS)
    at_step = reader.integer("at_step", minimum=0)
    port = reader.string("port", "")
    seconds = reader.number("seconds", 0.0, minimum=0.0)
    reader.done()
    if kind in ("nan", "corrupt") and not port:
        problems.add(join(path, "port"), f"fault kind {kind!r} needs the output port to spoil")
    if kind == "busy" and seconds <= 0.0:
        problems.add(join(path, "seconds"), "fault kind 'busy' needs seconds > 0 (how long "
                                            "the step computes)")
    return Fault(kind, at_step, port, seconds)


def _find_algebraic_loop(
    participants: Mapping[str, ParticipantConfig], links: Mapping[str, LinkConfig]
) -> list[LinkConfig] | None:
    """A cycle of zero-delay links through feedthrough participants, as the links along it."""
    edges: dict[str, list[LinkConfig]] = {}
    for link in links.values():
        src, dst = participants.get(link.src), participants.get(link.dst)
        if src is None or dst is None or link.delay_steps != 0:
            continue
        # A producer without feedthrough computes step-k outputs before it reads step-k
        # inputs, so a path through it never closes an algebraic loop.
        if src.ports.feedthrough and dst.ports.feedthrough:
            edges.setdefault(link.src, []).append(link)
    state: dict[str, int] = {}
    stack: list[LinkConfig] = []

    def visit(node: str) -> list[LinkConfig] | None:
        state[node] = 1
        for link in edges.get(node, []):
            if state.get(link.dst) == 1:
                start = next(i for i, lk in enumerate(stack) if lk.src == link.dst) \
                    if any(lk.src == link.dst for lk in stack) else len(stack)
                return [*stack[start:], link]
            if state.get(link.dst) is None:
                stack.append(link)
                found = visit(link.dst)
                if found:
                    return found
                stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if state.get(node) is None:
            found = visit(node)
            if found:
                return found
    return None


def parse_experiment(
    raw: Mapping[str, Any], *, base_dir: Path, source: str = "experiment"
) -> Experiment:
    """Validate a TOML table into an Experiment; raise ExperimentError listing every problem."""
    problems = Problems()
    raw = copy.deepcopy(dict(raw))
    top = TableReader(raw, "", problems)
    name = top.string("name", Path(source).stem or "experiment")
    description = top.string("description", "")
    dt = top.number("dt", exclusive_minimum=0.0)
    duration = top.number("duration", None, exclusive_minimum=0.0)
    steps_given = top.integer("steps", None, minimum=1)
    seed = top.integer("seed", 0, minimum=0)
    mode = top.string("mode", "lockstep", choices=MODES)
    realtime_factor = top.number("realtime_factor", 1.0, exclusive_minimum=0.0)
    max_lag = top.number("max_lag", None, exclusive_minimum=0.0)
    step_deadline = top.number("step_deadline", 5.0, exclusive_minimum=0.0)
    startup_timeout = top.number("startup_timeout", 30.0, exclusive_minimum=0.0)
    step_compute_limit = top.number("step_compute_limit", 300.0, exclusive_minimum=0.0)
    grant_window = top.integer("grant_window", 256, minimum=1)
    busy_wait = top.custom("busy_wait", _parse_seconds, 0.0005)
    rec = top.table_of("recording", {})
    recording = RecordingConfig(
        enabled=rec.boolean("enabled", True),
        ports=tuple(rec.raw("ports", ["*"])) if isinstance(rec.raw("ports", ["*"]), list)
        else ("*",),
        plot=rec.boolean("plot", True),
    )
    rec.done()
    if not isinstance(dt, float) or dt <= 0:
        dt = 1e-3
    steps = 0
    if duration is not None and steps_given is not None:
        problems.add("steps", "give either duration (seconds) or steps, not both")
    elif duration is not None:
        steps = max(1, math.floor(duration / dt + 0.5))
    elif steps_given is not None:
        steps = steps_given
    else:
        problems.add("duration", "required key is missing (or give steps)")
    if mode != "realtime" and top.has("max_lag"):
        problems.add("max_lag", "only applies to mode = \"realtime\"")

    participants: dict[str, ParticipantConfig] = {}
    ptable = top.table_of("participants")
    if not ptable.table:
        problems.add("participants", "an experiment needs at least one participant")
    for pname, ptab in ptable.table.items():
        ptable.known.append(pname)
        parsed = _parse_participant(pname, ptab, join("participants", pname), problems,
                                    base_dir, dt, steps or 1, seed)
        if parsed is not None:
            participants[pname] = parsed

    links: dict[str, LinkConfig] = {}
    ltable = top.table_of("links", {})
    fed: dict[tuple[str, str], str] = {}
    # Inputs some link names in `to`, whether or not that link is valid: a link with a
    # problem already has its own, so "not fed by any link" would only repeat it.
    claimed: set[tuple[str, str]] = set()
    notes: list[str] = []
    for lname, ltab in ltable.table.items():
        ltable.known.append(lname)
        path = join("links", lname)
        reader = TableReader(ltab, path, problems)
        src = reader.custom("from", _split_endpoint)
        dst = reader.custom("to", _split_endpoint)
        delay_raw = reader.raw("delay", 0)
        delay, note = _steps_value(delay_raw, join(path, "delay"), problems, dt, integer=True)
        jitter = reader.custom("jitter", lambda v, p, pr: _parse_jitter(v, p, pr, dt), None)
        drop = reader.number("drop", 0.0, minimum=0.0, maximum=1.0)
        if isinstance(drop, float) and drop >= 1.0:
            problems.add(join(path, "drop"), "a drop probability of 1 loses every message")
        initial_raw = reader.raw("initial", None)
        reader.done()
        if dst is not None:
            claimed.add(dst)
        if src is None or dst is None:
            continue
        message_type = None
        ok = True
        for (pname, port), end, direction in ((src, "from", "outputs"), (dst, "to", "inputs")):
            part = participants.get(pname)
            if part is None:
                if pname not in ptable.table:
                    problems.add(join(path, end), f"unknown participant {pname!r}; participants: "
                                 f"{', '.join(sorted(ptable.table)) or '(none)'}")
                ok = False
                continue
            table = getattr(part.ports, direction)
            if port not in table:
                problems.add(join(path, end), f"{pname} has no {direction[:-1]} {port!r}; "
                             f"{direction}: {', '.join(table) or '(none)'}")
                ok = False
        if not ok:
            continue
        out_type = participants[src[0]].ports.outputs[src[1]].message_type
        in_type = participants[dst[0]].ports.inputs[dst[1]].message_type
        if out_type is not in_type:
            problems.add(path, f"type mismatch: {src[0]}.{src[1]} sends {out_type.__name__} but "
                         f"{dst[0]}.{dst[1]} takes {in_type.__name__}")
            continue
        message_type = out_type
        if dst in fed:
            problems.add(join(path, "to"), f"{dst[0]}.{dst[1]} is already fed by link "
                         f"{fed[dst]!r}; an input takes one link")
            continue
        fed[dst] = lname
        initial = None
        if initial_raw is not None:
            initial = message_from_table(message_type, initial_raw, join(path, "initial"),
                                         problems)
        if delay is None:
            continue
        if note and "rounded" in note:
            notes.append(f"links.{lname}.delay: {note}")
        links[lname] = LinkConfig(
            name=lname, src=src[0], src_port=src[1], dst=dst[0], dst_port=dst[1],
            message_type=message_type, delay_steps=int(delay), delay_note=note, jitter=jitter,
            drop=float(drop), initial=initial,
        )

    for pname, part in participants.items():
        optional = part.ports.optional_inputs
        for port in part.ports.inputs:
            if (pname, port) not in claimed and port not in optional:
                problems.add(join("participants", pname),
                             f"input {pname}.{port} is not fed by any link "
                             "(add a [links.NAME] with to = \"" + f"{pname}.{port}\")")

    events = _parse_events(top.raw("events", []), participants, links, problems, dt,
                           steps or 1)
    placement = _parse_placement(top.table_of("placement", {}), ptable.table, problems)
    top.done()
    warnings = [] if problems else _warnings(raw, dt, steps, links)
    if not problems:
        loop = _find_algebraic_loop(participants, links)
        if loop:
            chain = " -> ".join(f"{lk.src}.{lk.src_port}" for lk in loop)
            chain += f" -> {loop[0].src}"
            problems.add("links", f"algebraic loop: {chain} (every participant on it has direct "
                         f"feedthrough and every link has delay 0); give one of the links "
                         f"{', '.join(lk.name for lk in loop)} a delay of at least 1 step")
    if problems:
        raise ExperimentError(problems, source)
    return Experiment(
        name=name, description=description, dt=dt, steps=steps, seed=seed, mode=mode,
        realtime_factor=realtime_factor, max_lag=max_lag, step_deadline=step_deadline,
        startup_timeout=startup_timeout, step_compute_limit=step_compute_limit,
        grant_window=grant_window, busy_wait=busy_wait,
        recording=recording,
        participants=participants, links=links, raw=raw, base_dir=base_dir, source=source,
        notes=tuple(notes), events=events, warnings=tuple(warnings), placement=placement,
    )


def _parse_placement(table: TableReader, participants: Mapping[str, Any],
                     problems: Problems) -> dict[str, tuple[str, ...]]:
    """``[placement]``: group name = [participants hosted by one process]."""
    placement: dict[str, tuple[str, ...]] = {}
    placed: dict[str, str] = {}
    for group, members in table.table.items():
        table.known.append(group)
        path = join("placement", group)
        if not _NAME.match(group) or group == "orchestrator":
            problems.add(path, "group names start with a letter and use letters, digits, '-' "
                         "and '_' ('orchestrator' is reserved)")
            continue
        if group in participants:
            problems.add(path, f"{group!r} is a participant's name: a group's process needs a "
                         "name of its own (its log file and credentials are named after it)")
            continue
        if not isinstance(members, list) or not members \
                or not all(isinstance(m, str) for m in members):
            problems.add(path, "expected a non-empty list of participant names, e.g. "
                         f"{group} = [\"plant\", \"motors\"]")
            continue
        ok = True
        for member in members:
            if member not in participants:
                problems.add(path, f"unknown participant {member!r}; participants: "
                             f"{', '.join(participants) or '(none)'}")
                ok = False
            elif member in placed:
                where = "this group" if placed[member] == group else f"group {placed[member]!r}"
                problems.add(path, f"{member!r} is already placed in {where}: a participant "
                             "runs in one process")
                ok = False
            else:
                placed[member] = group
        if ok:
            # members in the experiment's order: the schedule and the lead do not depend on
            # how the list was written
            placement[group] = tuple(n for n in participants if n in set(members))
    return placement


def _jitter_reach(jitter: Jitter | None) -> float:
    """How many steps a jitter draw typically adds: the top of its range, else its mean."""
    if jitter is None:
        return 0.0
    if jitter.dist == "uniform":
        return jitter.param("high")
    if jitter.dist == "empirical":
        return max(jitter.values, default=0.0)
    return jitter.param("mean")


def _warnings(raw: Mapping[str, Any], dt: float, steps: int,
              links: Mapping[str, LinkConfig]) -> list[str]:
    """What is valid but probably not what the author meant (shown, and in summary.json)."""
    out: list[str] = []
    duration = raw.get("duration")
    if isinstance(duration, (int, float)) and not isinstance(duration, bool):
        exact = duration / dt
        if abs(exact - round(exact)) > 1e-9 * max(1.0, abs(exact)):
            out.append(f"duration = {duration:g} s is {exact:g} steps of dt = {dt:g} s, not a "
                       f"whole number: the run has {steps} steps ({steps * dt:g} s)")
    for name, link in links.items():
        delay = link.delay_steps
        if "rounded to 0 steps" in link.delay_note:
            out.append(f"links.{name}.delay: {link.delay_note}: the link has no delay at all "
                       f"(a smaller dt would keep it)")
        if delay >= steps:
            out.append(f"links.{name}.delay: {delay} steps is at or beyond the run's "
                       f"{steps} steps: {link.dst}.{link.dst_port} never sees a message "
                       f"from {link.key}")
        elif delay + _jitter_reach(link.jitter) >= steps:
            out.append(f"links.{name}.jitter: delay plus jitter ({delay} + "
                       f"{_jitter_reach(link.jitter):g} steps) reaches the run's {steps} "
                       f"steps: a message from {link.key} delayed that much is never seen")
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    """``KEY=VALUE`` from --set: the value is read as TOML, or taken as a plain string."""
    if "=" not in text:
        raise ExperimentError([_problem("--set", f"expected KEY=VALUE, got {text!r}")], "--set")
    key, value = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ExperimentError([_problem("--set", f"bad key {key!r} in {text!r}")], "--set")
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key.split("."), parsed


def _problem(path: str, message: str):
    from cosim.services.runtime.params import Problem

    return Problem(path, message)


def _set_path(out: dict[str, Any], keys: list[str], value: Any, what: str) -> None:
    """Set the dotted ``keys`` of ``out`` to ``value`` in place, creating tables as needed."""
    node = out
    for i, key in enumerate(keys[:-1]):
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        if not isinstance(child, dict):
            raise ExperimentError(
                [_problem(".".join(keys[: i + 1]), f"{what}: not a table")], "--set"
            )
        node = child
    node[keys[-1]] = copy.deepcopy(value)


def apply_overrides(raw: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """A copy of ``raw`` with each --set KEY=VALUE applied (creating tables as needed)."""
    out = copy.deepcopy(raw)
    for text in overrides:
        keys, value = parse_override(text)
        _set_path(out, keys, value, f"--set {text!r}")
    return out


def apply_settings(raw: Mapping[str, Any],
                   settings: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    """A copy of ``raw`` with each (dotted key, TOML value) set, as --set KEY=VALUE would
    (the value already parsed: a study's variants and grid points)."""
    out = copy.deepcopy(dict(raw))
    for key, value in settings:
        keys = key.split(".")
        if not key or any(not part for part in keys):
            raise ExperimentError([_problem(key, f"bad key {key!r}")], "--set")
        _set_path(out, keys, value, f"setting {key!r}")
    return out


def load_experiment(
    path: str | Path, overrides: Iterable[str] = (), seed: int | None = None
) -> Experiment:
    """Read, override and validate an experiment file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ExperimentError([_problem("", f"cannot read {path}: {err.strerror}")],
                              str(path)) from None
    if b"\x00" in data:
        raise ExperimentError([_problem("", f"{path} is a binary file, not a TOML "
                                        "experiment")], str(path))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ExperimentError([_problem("", f"{path} is not UTF-8 text (byte "
                                        f"0x{data[err.start]:02x} at offset {err.start}); "
                                        "experiment files are UTF-8 TOML")],
                              str(path)) from None
    return load_experiment_text(text, base_dir=path.resolve().parent, source=str(path),
                                overrides=overrides, seed=seed)


def load_experiment_text(
    text: str, *, base_dir: Path, source: str, overrides: Iterable[str] = (),
    seed: int | None = None,
) -> Experiment:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ExperimentError([_problem("", f"not valid TOML: {err}")], source) from None
    raw = apply_overrides(raw, overrides)
    if seed is not None:
        raw["seed"] = seed
    return parse_experiment(raw, base_dir=base_dir, source=source)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, np.ndarray):
        return _toml_value(value.tolist())
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) \
            + " }"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _toml_key(key: str) -> str:
    return key if re.match(r"^[A-Za-z0-9_-]+$", key) else _toml_value(key)


def to_toml(table: Mapping[str, Any], prefix: str = "") -> str:
    """Serialise a table of TOML data (scalars, arrays, tables) back to TOML text."""
    lines: list[str] = []
    subtables: list[tuple[str, Mapping[str, Any]]] = []
    for key, value in table.items():
        if isinstance(value, Mapping):
            subtables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    out = "\n".join(lines)
    for key, value in subtables:
        name = f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key)
        body = to_toml(value, name)
        out += ("\n\n" if out else "") + f"[{name}]" + ("\n" + body if body else "")
    return out
