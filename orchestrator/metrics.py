"""Metrics of a run from its recording: tracking error, path, contact forces, torques, settings."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from cosim.messages.recording import WINDOW_RECORDS, Channel, read_windows
from cosim.orchestrator.config import Experiment
from cosim.services.controllers.kind import ControllerParams
from cosim.services.human.guide import SquarePath
from cosim.services.human.kind import GuideParams
from cosim.services.variant.kind import VariantParams


def tracking_pairs(exp: Experiment) -> list[tuple[str, str, str]]:
    """(controller, desired channel, actual channel) for each participant that publishes a
    ``desired`` JointState and reads a ``state`` input: the actual is that input's producer."""
    pairs = []
    for name, part in exp.participants.items():
        if "desired" not in part.ports.outputs or "state" not in part.ports.inputs:
            continue
        for link in exp.inputs_of(name):
            if link.dst_port == "state":
                pairs.append((name, f"{name}.desired", link.key))
    return pairs


def aligned_steps(desired: Channel, actual: Channel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    common, i_d, i_a = np.intersect1d(desired.k, actual.k, return_indices=True)
    return common, i_d, i_a


def resolved_params(exp: Experiment, participant: str) -> tuple[str, Any]:
    """(kind, params) of a participant, looking through a variant to the alternative it runs."""
    part = exp.participants[participant]
    if isinstance(part.params, VariantParams):
        return part.params.kind, part.params.params
    return part.kind, part.params


def ee_not_reported(exp: Experiment, producer: str, *, finite: bool) -> str | None:
    """Why ``producer``'s JointState carries no end-effector position, or None when it does.

    A kind reports one when its parameters name the site it reads (``ee_site``, as the
    MuJoCo plant does); the FMU kind maps only q, q̇ and τ to variables and fills ee_pos
    with a placeholder, which must not be read as a position. A non-finite ee_pos also
    counts as not reported (``finite``: every recorded ee_pos is finite).
    """
    kind, params = resolved_params(exp, producer)
    if not getattr(params, "ee_site", None):
        return f"{producer} (kind {kind}) reports no end-effector position"
    if not finite:
        return f"{producer} reports a non-finite end-effector position"
    return None


@dataclass(frozen=True)
class Joint:
    """One recorded joint coordinate: its name and whether it turns (rad) or slides (m)."""

    name: str
    prismatic: bool = False


@lru_cache(maxsize=16)
def _model_joints(model_path: str) -> tuple[Joint, ...] | None:
    """The joints of an MJCF model in qpos order; None unless each has one coordinate."""
    import mujoco

    try:
        model = mujoco.MjModel.from_xml_path(model_path)
    except (ValueError, OSError):
        return None
    if model.nq != model.njnt:
        return None  # ball or free joints: no one name per coordinate
    order = sorted(range(model.njnt), key=lambda j: int(model.jnt_qposadr[j]))
    return tuple(Joint(model.joint(j).name or f"q{j + 1}",
                       int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE))
                 for j in order)


def joints_of(exp: Experiment, controller: str, n: int) -> tuple[Joint, ...]:
    """The names of the ``n`` joints a controller tracks: from the MJCF model of the plant
    it reads (the model the run simulated), else from the controller's own model, else q1..qn."""
    producers = [lk.src for lk in exp.inputs_of(controller) if lk.dst_port == "state"]
    for name in (*producers, controller):
        path = getattr(resolved_params(exp, name)[1], "model_path", None)
        joints = _model_joints(str(path)) if path else None
        if joints is not None and len(joints) == n:
            return joints
    return tuple(Joint(f"q{j + 1}") for j in range(n))


def springs_of(exp: Experiment, controller: str) -> list[tuple[int, int, float]]:
    """(motor dof, link dof, gear ratio N) of each series elastic actuator the controller
    drives; the spring's deflection is q_motor − N q_link (N = 1 without a gear after it)."""
    params = exp.participants[controller].params
    actuation = getattr(params, "actuation", None)
    if actuation is None:
        return []
    return [(m, lk, n) for m, lk, k, n in zip(actuation.motor, actuation.link,
                                              actuation.stiffness, actuation.ratios,
                                              strict=True) if k > 0.0 and m != lk]


# Rows per block of a Series: its memory, whatever the length of the run.
SERIES_BLOCK = 8192


class Series:
    """Running statistics of a series of rows (one column per joint, say): count, sum,
    sum of squares, sum of |x|, max, max |x| and the last row, in memory that does not grow
    with the series.

    Rows are reduced in blocks of SERIES_BLOCK and the blocks' sums added with math.fsum,
    so the figures depend on the rows alone, not on how they were fed (window by window or
    all at once): the same recording gives the same metrics in either engine.
    """

    def __init__(self, columns: int) -> None:
        self.columns = columns
        self.count = 0
        self._block = np.empty((SERIES_BLOCK, columns))
        self._filled = 0
        self._sums: list[np.ndarray] = []  # per block: sum, sum of squares, sum of |x|
        self._max = np.full(columns, -np.inf)
        self._max_abs = np.zeros(columns)
        self.last = np.full(columns, np.nan)

    def add(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        rows = rows.reshape(len(rows), self.columns)
        if len(rows) == 0:
            return
        self.count += len(rows)
        self.last = rows[-1].copy()
        start = 0
        while start < len(rows):
            take = min(SERIES_BLOCK - self._filled, len(rows) - start)
            self._block[self._filled:self._filled + take] = rows[start:start + take]
            self._filled += take
            start += take
            if self._filled == SERIES_BLOCK:
                self._reduce()

    def _reduce(self) -> None:
        block = self._block[:self._filled]
        if self._filled:
            self._sums.append(np.stack([block.sum(axis=0), (block * block).sum(axis=0),
                                        np.abs(block).sum(axis=0)]))
            self._max = np.maximum(self._max, block.max(axis=0))
            self._max_abs = np.maximum(self._max_abs, np.abs(block).max(axis=0))
        self._filled = 0

    def _totals(self) -> np.ndarray:
        self._reduce()
        if not self._sums:
            return np.full((3, self.columns), np.nan)
        sums = np.stack(self._sums)  # (blocks, 3, columns)
        return np.array([[math.fsum(sums[:, i, j]) for j in range(self.columns)]
                         for i in range(3)])

    def mean(self) -> np.ndarray:
        return self._totals()[0] / self.count

    def rms(self) -> np.ndarray:
        return np.sqrt(self._totals()[1] / self.count)

    def mean_abs(self) -> np.ndarray:
        return self._totals()[2] / self.count

    def max(self) -> np.ndarray:
        self._reduce()
        return self._max.copy()

    def max_abs(self) -> np.ndarray:
        self._reduce()
        return self._max_abs.copy()


class TrackingMetrics:
    """Per controller: joint RMSE / max error (rad, or m for a sliding joint) of the joints it
    tracks, named; for series elastic actuators the springs' deflections θ − q apart from
    the joint errors (a rotor's reference is its link's, so its "error" is the deflection);
    end-effector RMSE / max / final error (m) where the plant reports an end-effector.

    Fed a recording window by window (``feed``), it keeps running statistics of the
    per-step errors (Series), so a run of any length costs a few kB.
    """

    def __init__(self, exp: Experiment) -> None:
        self.exp = exp
        self._pairs = tracking_pairs(exp)
        self._errors: dict[str, Series] = {}
        self._ee: dict[str, Series] = {}
        self._deflections: dict[str, Series] = {}
        self._ee_finite = {c: True for c, _, _ in self._pairs}
        self._layout: dict[str, tuple[tuple[Joint, ...], list[int]]] = {}
        self._springs = {c: springs_of(exp, c) for c, _, _ in self._pairs}
        # a producer that names no end-effector site has only a placeholder ee_pos
        self._ee_kept = {c: ee_not_reported(exp, a.split(".", 1)[0], finite=True) is None
                         for c, _, a in self._pairs}

    def feed(self, channels: Mapping[str, Channel]) -> TrackingMetrics:
        for controller, dname, aname in self._pairs:
            desired, actual = channels.get(dname), channels.get(aname)
            if actual is None:
                continue
            self._ee_finite[controller] &= bool(np.all(np.isfinite(actual["ee_pos"])))
            springs = self._springs[controller]
            if springs:  # from every recorded state, whether or not a reference is beside it
                q = actual["q"]
                self._deflections.setdefault(controller, Series(len(springs))).add(
                    np.stack([q[:, m] - n * q[:, lk] for m, lk, n in springs], axis=1))
            if desired is None:
                continue
            if controller not in self._layout:
                joints = joints_of(self.exp, controller, desired["q"].shape[1])
                tracked = [j for j in range(len(joints))
                           if j not in {m for m, _, _ in springs}]
                self._layout[controller] = (joints, tracked)
            _, tracked = self._layout[controller]
            _, i_d, i_a = aligned_steps(desired, actual)
            if len(i_d) == 0:
                continue
            self._errors.setdefault(controller, Series(len(tracked))).add(
                desired["q"][i_d][:, tracked] - actual["q"][i_a][:, tracked])
            if self._ee_kept[controller]:
                self._ee.setdefault(controller, Series(1)).add(
                    np.linalg.norm(desired["ee_pos"][i_d] - actual["ee_pos"][i_a], axis=1))
        return self

    def result(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for controller, _dname, aname in self._pairs:
            err = self._errors.get(controller)
            if err is None:
                continue
            joints, tracked = self._layout[controller]
            springs = self._springs[controller]
            entry: dict[str, Any] = {
                "compared_steps": err.count,
                "joints": [joints[j].name for j in tracked],
                "joint_rmse_rad": err.rms().tolist(),
                "joint_max_abs_error_rad": err.max_abs().tolist(),
            }
            if any(joints[j].prismatic for j in tracked):
                entry["joint_units"] = ["m" if joints[j].prismatic else "rad" for j in tracked]
            if springs:
                deflection = self._deflections[controller]
                entry["spring_deflection"] = {
                    "joints": [joints[lk].name for _, lk, _ in springs],
                    "definition": "motor-side angle minus link angle (rad)",
                    "mean_rad": deflection.mean().tolist(),
                    "rms_rad": deflection.rms().tolist(),
                    "max_abs_rad": deflection.max_abs().tolist(),
                }
            producer = aname.split(".", 1)[0]
            missing = ee_not_reported(self.exp, producer, finite=self._ee_finite[controller])
            if missing:
                entry["ee_not_reported"] = missing
            else:
                ee = self._ee[controller]
                entry.update({
                    "ee_rmse_m": float(ee.rms()[0]),
                    "ee_max_error_m": float(ee.max()[0]),
                    "ee_final_error_m": float(ee.last[0]),
                })
            out[controller] = entry
        return out


def tracking_metrics(exp: Experiment, channels: Mapping[str, Channel]) -> dict[str, Any]:
    """TrackingMetrics of a whole recording."""
    return TrackingMetrics(exp).feed(channels).result()


def distance_to_polygon(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Euclidean distance (3-D) of each point to the closed polygon through ``corners``:
    the least distance to any of its straight sides, so sharp corners count as drawn."""
    best = np.full(len(points), np.inf)
    for start, end in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        side = end - start
        s = np.clip((points - start) @ side / (side @ side), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (start + s[:, None] * side), axis=1))
    return best


def guide_squares(exp: Experiment) -> dict[str, tuple[str, SquarePath]]:
    """Per guiding person: (the channel of the end effector it guides, its square path)."""
    out = {}
    for name, part in exp.participants.items():
        interaction = getattr(part.params, "interaction", None)
        if not isinstance(interaction, GuideParams):
            continue
        link = next((lk for lk in exp.inputs_of(name) if lk.dst_port == "state"), None)
        if link is not None:
            out[name] = (link.key, SquarePath(interaction.center, interaction.side,
                                              interaction.period_s, interaction.plane))
    return out


class SquarePathMetrics:
    """Per guiding person: distance (m) of the actual end effector from the intended square
    (the sharp-cornered outline the hand aims along, ``distance_to_polygon``), per lap of
    the path's period: mean, RMS and max; a last lap cut short by the run's end says so.
    Fed window by window; keeps running statistics per lap."""

    def __init__(self, exp: Experiment) -> None:
        self.exp = exp
        self._guides = guide_squares(exp)
        self._laps: dict[str, dict[int, Series]] = {name: {} for name in self._guides}
        self._finite = {name: True for name in self._guides}

    def feed(self, channels: Mapping[str, Channel]) -> SquarePathMetrics:
        for name, (aname, square) in self._guides.items():
            actual = channels.get(aname)
            if actual is None or len(actual) == 0:
                continue
            ee = actual["ee_pos"]
            self._finite[name] &= bool(np.all(np.isfinite(ee)))
            distance = distance_to_polygon(ee, square.corners)
            lap_of = np.floor(actual.k * self.exp.dt / square.period_s + 1e-9).astype(int)
            for lap in np.unique(lap_of):
                self._laps[name].setdefault(int(lap), Series(1)).add(distance[lap_of == lap])
        return self

    def result(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, (aname, square) in self._guides.items():
            if not self._laps[name]:
                continue
            producer = aname.split(".", 1)[0]
            missing = ee_not_reported(self.exp, producer, finite=self._finite[name])
            if missing:
                out[name] = {"ee_not_reported": missing}
                continue
            laps = []
            for lap, d in sorted(self._laps[name].items()):
                laps.append({
                    "lap": lap + 1,
                    "complete": bool((lap + 1) * square.period_s
                                     <= self.exp.steps * self.exp.dt + 1e-9),
                    "samples": d.count,
                    "mean_m": float(d.mean()[0]),
                    "rms_m": float(d.rms()[0]),
                    "max_m": float(d.max()[0]),
                })
            out[name] = {"channel": aname, "side_m": square.side, "period_s": square.period_s,
                         "laps": laps}
        return out


def square_path_metrics(exp: Experiment, channels: Mapping[str, Channel]) -> dict[str, Any]:
    """SquarePathMetrics of a whole recording."""
    return SquarePathMetrics(exp).feed(channels).result()


def controller_settings(exp: Experiment) -> dict[str, Any]:
    """The law, gains and model error of every controller participant, as parsed."""
    out = {}
    for name, part in exp.participants.items():
        params = part.params
        if isinstance(params, ControllerParams):
            out[name] = {"law": params.law, **_plain(params.law_params),
                         "model": Path(params.model_path).stem,
                         "mass_error": params.mass_error}
    return out


def _plain(law_params: Any) -> dict[str, Any]:
    """A law's Params dataclass as JSON-ready values (tuples as lists, tables as dicts)."""
    if law_params is None or not dataclasses.is_dataclass(law_params):
        return {}
    return json.loads(json.dumps(dataclasses.asdict(law_params), default=list))


def _differences(base: Any, run: Any, path: str, out: dict[str, Any]) -> None:
    if isinstance(base, dict) and isinstance(run, dict):
        for key in run:
            where = f"{path}.{key}" if path else key
            if key not in base:
                out[where] = run[key]
            else:
                _differences(base[key], run[key], where, out)
        for key in base.keys() - run.keys():
            out[f"{path}.{key}" if path else key] = None
    elif base != run:
        out[path] = run


def overrides_of(exp: Experiment) -> dict[str, Any] | None:
    """What ``--set`` and ``--seed`` changed: every key whose value in the run differs from
    the experiment file (``--seed`` shows as ``seed``); None when the file cannot be read."""
    try:
        base = tomllib.loads(Path(exp.source).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError):
        return None
    raw = dict(exp.raw)
    raw.pop("resolved", None)
    base.pop("resolved", None)
    out: dict[str, Any] = {}
    _differences(base, raw, "", out)
    return out


def _force_stats(force: Series) -> dict[str, float]:
    return {
        "mean_n": float(force.mean()[0]),
        "rms_n": float(force.rms()[0]),
        "max_n": float(force.max()[0]),
    }


def _first_names(channel: Channel) -> list[str]:
    return list(channel["names"][0]) if channel.type == "NamedVector" else []


class ForceMetrics:
    """Force statistics (N) of every recorded Wrench (norm of its force) and of every
    NamedVector carrying a ``force_n`` entry (a force sensor reading); where the reading also
    carries ``target_force_n``, the mean, mean absolute and RMS error of force − target.
    Fed window by window; keeps running statistics (Series)."""

    def __init__(self) -> None:
        self._forces: dict[str, Series] = {}
        self._errors: dict[str, Series] = {}
        self._names: dict[str, list[str]] = {}  # the entries of a channel's first message

    def feed(self, channels: Mapping[str, Channel]) -> ForceMetrics:
        for name, channel in channels.items():
            if len(channel) == 0:
                continue
            if channel.type == "Wrench":
                self._forces.setdefault(name, Series(1)).add(
                    np.linalg.norm(channel["force"], axis=1))
            elif channel.type == "NamedVector":
                names = self._names.setdefault(name, _first_names(channel))
                if "force_n" not in names:
                    continue
                values = channel["values"]
                force = values[:, names.index("force_n")]
                self._forces.setdefault(name, Series(1)).add(force)
                if "target_force_n" in names:
                    self._errors.setdefault(name, Series(1)).add(
                        force - values[:, names.index("target_force_n")])
        return self

    def result(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in sorted(self._forces):
            force = self._forces[name]
            entry: dict[str, Any] = {"samples": force.count, **_force_stats(force)}
            if name in self._errors:
                error = self._errors[name]
                entry["error_mean_n"] = float(error.mean()[0])
                entry["error_mean_abs_n"] = float(error.mean_abs()[0])
                entry["error_rms_n"] = float(error.rms()[0])
            out[name] = entry
        return out


def force_metrics(channels: Mapping[str, Channel]) -> dict[str, Any]:
    """ForceMetrics of a whole recording."""
    return ForceMetrics().feed(channels).result()


TORQUE_SUFFIX = "_torque_nm"


class TorqueMetrics:
    """Torque statistics (N·m) of every NamedVector entry named ``*_torque_nm`` (the cuff's
    interaction torques and the elastic modules' readings of a leg): mean, RMS and max |τ|
    per entry, keyed by channel and then by the entry's name without the suffix. Fed window
    by window; keeps running statistics (Series)."""

    def __init__(self) -> None:
        self._entries: dict[str, dict[str, tuple[int, Series]]] = {}
        self._samples: dict[str, int] = {}

    def feed(self, channels: Mapping[str, Channel]) -> TorqueMetrics:
        for name, channel in channels.items():
            if len(channel) == 0 or channel.type != "NamedVector":
                continue
            entries = self._entries.get(name)
            if entries is None:
                entries = self._entries[name] = {
                    entry[: -len(TORQUE_SUFFIX)]: (i, Series(1))
                    for i, entry in enumerate(_first_names(channel))
                    if entry.endswith(TORQUE_SUFFIX)}
            if not entries:
                continue
            self._samples[name] = self._samples.get(name, 0) + len(channel)
            values = channel["values"]
            for i, torque in entries.values():
                torque.add(values[:, i])
        return self

    def result(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in sorted(self._entries):
            entries = self._entries[name]
            if not entries:
                continue
            stats = {
                entry: {"mean_nm": float(torque.mean()[0]), "rms_nm": float(torque.rms()[0]),
                        "max_abs_nm": float(torque.max_abs()[0])}
                for entry, (_, torque) in entries.items()}
            out[name] = {"samples": self._samples[name], **stats}
        return out


def torque_metrics(channels: Mapping[str, Channel]) -> dict[str, Any]:
    """TorqueMetrics of a whole recording."""
    return TorqueMetrics().feed(channels).result()


# How far back (steps) a prediction's source state is looked up across windows: a link
# delay longer than this (65 s at 1 ms) leaves those predictions uncompared.
PREDICTION_LOOKBACK_STEPS = 1 << 16


class PredictionTrack:
    """One predicting participant's pairing of its predictions with the states that
    followed, fed window by window: states are kept back PREDICTION_LOOKBACK_STEPS, and a
    prediction whose successor state has not been read yet waits for it.

    With ``figure_stride`` it also keeps, for a figure, the pairs of the first prediction
    of every ``figure_stride`` steps: (t of the state that followed, prediction row, state).
    """

    def __init__(self, dt: float, figure_stride: int | None = None) -> None:
        self.dt = dt
        self.seen = {"prediction": False, "input": False, "state": False}
        self.n: int | None = None
        self.states: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.last_state = -1
        # (prediction step, prediction row, source step)
        self.waiting: list[tuple[int, np.ndarray, int]] = []
        self.errors: Series | None = None  # prediction − the state that followed
        self.guess_errors: Series | None = None  # q + q̇·dt − the state that followed
        self.stds: Series | None = None
        self.figure_stride = figure_stride
        self._last_bucket = -1
        self.figure_pairs: list[tuple[float, np.ndarray, np.ndarray]] = []

    @property
    def seen_all(self) -> bool:
        """Its prediction, its input and the state channel were all recorded."""
        return all(self.seen.values())

    def feed(self, pred: Channel | None, seen: Channel | None, actual: Channel | None) -> None:
        if actual is not None and len(actual):
            self.seen["state"] = True
            q, dq = actual["q"], actual["dq"]
            for i, k in enumerate(actual.k.tolist()):
                self.states[k] = (q[i], dq[i])
            self.last_state = max(self.last_state, int(actual.k.max()))
        rows = self.waiting
        self.waiting = []
        if pred is not None and seen is not None and len(pred):
            self.seen["prediction"] = self.seen["input"] = True
            if self.n is None:
                self.n = sum(1 for x in pred["names"][0] if x.startswith("q_next["))
            source = dict(zip(seen.k.tolist(), seen["values"][:, 0].astype(int).tolist(),
                              strict=True))
            values = pred["values"]
            rows = rows + [(k, values[i], source.get(k, -1))
                           for i, k in enumerate(pred.k.tolist())]
        elif pred is not None and len(pred):
            self.seen["prediction"] = True
        elif seen is not None and len(seen):
            self.seen["input"] = True
        self._pair(rows)
        oldest = self.last_state - PREDICTION_LOOKBACK_STEPS
        if self.states and min(self.states) < oldest:
            self.states = {k: v for k, v in self.states.items() if k >= oldest}

    def _pair(self, rows: list[tuple[int, np.ndarray, int]]) -> None:
        errors, guess_errors, stds = [], [], []
        n = self.n
        for k, row, s in rows:
            if s < 0 or not np.all(np.isfinite(row)):
                continue
            if s + 1 not in self.states:
                if s + 1 > self.last_state:
                    self.waiting.append((k, row, s))  # the state after it is still to come
                continue
            if s not in self.states:
                continue
            (q_now, dq_now), (q_after, _) = self.states[s], self.states[s + 1]
            errors.append(row[:n] - q_after)
            guess = q_now + dq_now * self.dt
            guess_errors.append(guess - q_after)
            stds.append(np.sqrt(np.maximum(row[n:2 * n], 0.0)))
            if self.figure_stride is not None and k // self.figure_stride != self._last_bucket:
                self._last_bucket = k // self.figure_stride
                self.figure_pairs.append(((s + 1) * self.dt, row, q_after))
        if errors:
            if self.errors is None:
                self.errors, self.guess_errors, self.stds = Series(n), Series(n), Series(n)
            self.errors.add(np.array(errors))
            self.guess_errors.add(np.array(guess_errors))  # type: ignore[union-attr]
            self.stds.add(np.array(stds))  # type: ignore[union-attr]


def predicting(exp: Experiment) -> dict[str, str]:
    """{participant: the key of the state it reads} of each that publishes ``prediction``."""
    out = {}
    for name, part in exp.participants.items():
        if "prediction" not in part.ports.outputs or "state" not in part.ports.inputs:
            continue
        link = next((lk for lk in exp.inputs_of(name) if lk.dst_port == "state"), None)
        if link is not None:
            out[name] = link.key
    return out


def feed_prediction(track: PredictionTrack, name: str, key: str,
                    channels: Mapping[str, Channel]) -> None:
    track.feed(channels.get(f"{name}.prediction"), channels.get(f"{name}.in.state"),
               channels.get(key))


class PredictionMetrics:
    """One-step prediction error of every participant that publishes ``prediction``
    (q_next[j], var[j]) from a ``state`` input: against the state that actually followed,
    next to the error of the constant-velocity guess q + q̇·dt as a yardstick. Fed window
    by window; a prediction whose successor state is in a later window waits for it."""

    def __init__(self, exp: Experiment) -> None:
        self._tracks = {name: (key, PredictionTrack(exp.dt))
                        for name, key in predicting(exp).items()}

    def feed(self, channels: Mapping[str, Channel]) -> PredictionMetrics:
        for name, (key, track) in self._tracks.items():
            feed_prediction(track, name, key, channels)
        return self

    def result(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, (_, track) in self._tracks.items():
            if not track.seen_all:
                continue
            if track.errors is None:
                out[name] = {"predicted_steps": 0}
                continue
            out[name] = {
                "predicted_steps": track.errors.count,
                "rmse_rad": track.errors.rms().tolist(),
                "constant_velocity_rmse_rad": track.guess_errors.rms().tolist(),  # type: ignore[union-attr]
                "mean_predicted_std_rad": track.stds.mean().tolist(),  # type: ignore[union-attr]
            }
        return out


def prediction_metrics(exp: Experiment, channels: Mapping[str, Channel]) -> dict[str, Any]:
    """PredictionMetrics of a whole recording."""
    return PredictionMetrics(exp).feed(channels).result()


class RunMetrics:
    """Every metric of a run's summary, fed its recording window by window."""

    def __init__(self, exp: Experiment) -> None:
        self.tracking = TrackingMetrics(exp)
        self.force = ForceMetrics()
        self.torque = TorqueMetrics()
        self.prediction = PredictionMetrics(exp)
        self.square_path = SquarePathMetrics(exp)

    def feed(self, channels: Mapping[str, Channel]) -> RunMetrics:
        for metric in (self.tracking, self.force, self.torque, self.prediction,
                       self.square_path):
            metric.feed(channels)
        return self

    def result(self) -> dict[str, Any]:
        """{"tracking": ..., and "force", "torque", "prediction", "square_path" where there
        is something to say}; a non-finite figure is null (NaN) or "inf"/"-inf", as JSON
        has no such numbers."""
        out: dict[str, Any] = {"tracking": self.tracking.result()}
        for name, metric in (("force", self.force), ("torque", self.torque),
                             ("prediction", self.prediction),
                             ("square_path", self.square_path)):
            value = metric.result()
            if value:
                out[name] = value
        return json_safe(out)


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced: NaN by None, ±inf by "inf"/"-inf"."""
    if isinstance(value, float):
        if math.isfinite(value):
            return value
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    return value


def recording_metrics(exp: Experiment, path: Path, *,
                      window_records: int = WINDOW_RECORDS) -> dict[str, Any]:
    """RunMetrics of a recording (a run folder or its recording.mcap), read window by
    window so that it holds a few MB whatever the run's length."""
    metrics = RunMetrics(exp)
    for window in read_windows(path, window_records=window_records):
        metrics.feed(window)
    return metrics.result()
