"""A run's figures from its recording: tracking, path, springs, forces, GP prediction, motors."""

from __future__ import annotations

import json
import re
import tomllib
from collections.abc import Callable, Mapping
from contextvars import ContextVar
from pathlib import Path
from typing import Any

import numpy as np

from cosim.messages.recording import (
    Channel,
    channel_rows,
    joined_channels,
    read_windows,
    recorded_rows,
)
from cosim.orchestrator.config import Experiment, parse_experiment
from cosim.orchestrator.metrics import (
    TORQUE_SUFFIX,
    PredictionTrack,
    aligned_steps,
    controller_settings,
    distance_to_polygon,
    ee_not_reported,
    feed_prediction,
    guide_squares,
    joints_of,
    predicting,
    springs_of,
    tracking_pairs,
)
from cosim.orchestrator.runfolder import FIGURE_FORMATS, FIGURES

FORMATS = FIGURE_FORMATS
DEFAULT_DPI = 150

_LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 8,
           "frameon": False, "borderaxespad": 0.0}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _format_values(values: Any) -> str:
    if not isinstance(values, list):
        return f"{values:g}" if isinstance(values, float) else str(values)
    if len(set(values)) == 1:
        return f"{values[0]:g}"
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def run_caption(exp: Experiment) -> str:
    """Law and gains, link delays and seed: the line under every figure's title."""
    laws = []
    for s in controller_settings(exp).values():
        # the law's own parameters (gains, stiffness...), not its nested tables ([motor],
        # vsc's per-joint [[joints]])
        own = [f"{key} {_format_values(value)}" for key, value in s.items()
               if key not in ("law", "model", "mass_error") and not isinstance(value, dict)
               and not (isinstance(value, list) and any(isinstance(v, dict) for v in value))]
        if s["mass_error"]:
            own.append(f"mass error {s['mass_error']:+.0%}")
        laws.append(f"{s['law']} ({', '.join(own)})" if own else s["law"])
    delays = []
    for name, link in exp.links.items():
        if link.delay_steps or link.jitter is not None or link.drop:
            text = f"{name} {link.delay_steps * exp.dt * 1e3:g} ms"
            if link.jitter is not None:
                text += f" + {link.jitter.dist} jitter"
            if link.drop:
                text += f", {link.drop:.0%} drop"
            delays.append(text)
    return (f"{'; '.join(laws) or 'no controller'} · delays: "
            f"{', '.join(delays) or 'none'} · seed {exp.seed}")


# A series in a figure shows at most this many samples (about 20 per pixel column of an
# 8-inch figure at 150 dpi); a longer run is drawn from every stride-th step.
FIGURE_SAMPLES = 25_000

# What the figures being drawn leave out ("every 40th step shown"), under their caption.
_THINNING: ContextVar[str] = ContextVar("figure_thinning", default="")


def figure_stride(rows: int) -> int:
    """The step stride that keeps a channel of ``rows`` messages within FIGURE_SAMPLES."""
    return max(1, -(-rows // FIGURE_SAMPLES))


class FigureChannels(dict):
    """Channels for figures, with each predicting participant's (t, prediction rows,
    states) pairs made at full resolution before thinning (``prediction_pairs``)."""

    prediction_pairs: dict[str, list[tuple[float, np.ndarray, np.ndarray]]]


class ThinnedRecording:
    """The first row of every ``stride`` steps of each channel, gathered from a recording's
    windows (``read_windows``): what figures of a run of any length are drawn from. With a
    stride of 1 it is the recording. A GP's predictions are paired with the state that
    followed before thinning (the state one step later is not among the kept rows)."""

    def __init__(self, exp: Experiment, stride: int) -> None:
        self.stride = int(stride)
        self._parts: dict[str, list[Channel]] = {}
        self._last_bucket: dict[str, int] = {}
        self._predictions = {name: (key, PredictionTrack(exp.dt, figure_stride=self.stride))
                             for name, key in predicting(exp).items()}

    def feed(self, channels: Mapping[str, Channel]) -> ThinnedRecording:
        for name, (key, track) in self._predictions.items():
            feed_prediction(track, name, key, channels)
        for name, channel in channels.items():
            if self.stride == 1 or len(channel) == 0:
                self._parts.setdefault(name, []).append(channel)
                continue
            bucket = channel.k // self.stride
            keep = np.empty(len(bucket), dtype=bool)
            keep[0] = bucket[0] != self._last_bucket.get(name, -1)
            keep[1:] = bucket[1:] != bucket[:-1]
            self._last_bucket[name] = int(bucket[-1])
            self._parts.setdefault(name, []).append(channel_rows(channel, keep))
        return self

    def result(self) -> FigureChannels:
        out = FigureChannels({name: parts[0] if len(parts) == 1 else joined_channels(parts)
                              for name, parts in self._parts.items()})
        out.prediction_pairs = {name: track.figure_pairs
                                for name, (_, track) in self._predictions.items()}
        return out


def _finish(fig: Any, exp: Experiment, what: str, path: Path, dpi: int) -> None:
    thinning = _THINNING.get()
    caption = run_caption(exp) + (f" · {thinning}" if thinning else "")
    fig.suptitle(f"{exp.name}: {what}\n{caption}", fontsize=9)
    # Fixed metadata: the same run redrawn gives the same pdf/svg bytes.
    metadata = {"Date": None} if path.suffix == ".svg" else {}
    if path.suffix == ".pdf":
        metadata = {"CreationDate": None}
    fig.savefig(path, dpi=dpi, metadata=metadata)
    _pyplot().close(fig)


def _panels(n: int, height: float = 2.0, width: float = 8.0):
    fig, axes = _pyplot().subplots(n, 1, figsize=(width, 0.9 + height * n), squeeze=False,
                                   constrained_layout=True, sharex=True)
    return fig, axes[:, 0]


def _first_pair(exp: Experiment, channels: dict[str, Channel]) -> tuple[str, str, str] | None:
    pairs = [p for p in tracking_pairs(exp) if p[1] in channels and p[2] in channels]
    return pairs[0] if pairs else None


def draw_tracking(exp: Experiment, channels: dict[str, Channel], path: Path, dpi: int) -> str:
    """Tracking error of each joint (deg, or mm for a sliding joint), and of the end effector
    where the plant reports one; '' when drawn, else why not."""
    pair = _first_pair(exp, channels)
    if pair is None:
        return "no controller publishes a desired state next to the state it reads"
    controller, dname, aname = pair
    desired, actual = channels[dname], channels[aname]
    k, i_d, i_a = aligned_steps(desired, actual)
    joints = joints_of(exp, controller, desired["q"].shape[1])
    rotors = {m for m, _, _ in springs_of(exp, controller)}
    tracked = [j for j in range(len(joints)) if j not in rotors]
    missing = _ee_missing(exp, aname, actual)
    if not tracked and missing:
        return f"{controller} tracks no joint outside its springs and {missing}"
    fig, axes = _panels(len(tracked) + (0 if missing else 1))
    t = k * exp.dt
    for ax, j in zip(axes, tracked, strict=False):
        scale, unit = (1e3, "mm") if joints[j].prismatic else (180.0 / np.pi, "deg")
        ax.plot(t, scale * (desired["q"][i_d, j] - actual["q"][i_a, j]), linewidth=0.9,
                label="desired − actual")
        ax.axhline(0.0, color="0.6", linewidth=0.6)
        ax.set_ylabel(f"{joints[j].name} error ({unit})")
    if not missing:
        ax = axes[-1]
        ee = np.linalg.norm(desired["ee_pos"][i_d] - actual["ee_pos"][i_a], axis=1)
        ax.plot(t, 1e3 * ee, linewidth=0.9, color="C3", label="|desired − actual|")
        ax.set_ylabel("end effector (mm)")
    axes[0].legend(**_LEGEND)
    axes[-1].set_xlabel("time (s)")
    _finish(fig, exp, f"{controller} tracking error ({aname} against {dname})", path, dpi)
    return ""


def _ee_missing(exp: Experiment, aname: str, actual: Channel) -> str | None:
    finite = len(actual) == 0 or bool(np.all(np.isfinite(actual["ee_pos"])))
    return ee_not_reported(exp, aname.split(".", 1)[0], finite=finite)


def _plane_axes(points: np.ndarray) -> tuple[int, int]:
    """The two Cartesian axes the path spreads along most, in x, y, z order."""
    spread = np.ptp(points, axis=0)
    a, b = sorted(np.argsort(spread)[-2:].tolist())
    return a, b


def draw_path(exp: Experiment, channels: dict[str, Channel], path: Path, dpi: int) -> str:
    """The end effector's path in its plane against the controller's desired path and any
    guiding person's square, with the distance from the square over time."""
    pair = _first_pair(exp, channels)
    if pair is None:
        return "no controller publishes a desired state next to the state it reads"
    controller, dname, aname = pair
    desired, actual = channels[dname], channels[aname]
    missing = _ee_missing(exp, aname, actual)
    if missing:
        return missing
    squares = [sq for channel, sq in guide_squares(exp).values() if channel == aname]
    plt = _pyplot()
    if squares:
        fig, (ax, dist_ax) = plt.subplots(1, 2, figsize=(11, 4.8), constrained_layout=True,
                                          gridspec_kw={"width_ratios": [1, 1.3]})
    else:
        fig, ax = plt.subplots(figsize=(7, 5.2), constrained_layout=True)
    a, b = _plane_axes(np.vstack([actual["ee_pos"], desired["ee_pos"]]))
    ax.plot(actual["ee_pos"][:, a], actual["ee_pos"][:, b], linewidth=0.9, label="actual")
    ax.plot(desired["ee_pos"][:, a], desired["ee_pos"][:, b], "--", linewidth=1.2,
            label=f"desired ({controller})")
    for square in squares:
        closed = np.vstack([square.corners, square.corners[:1]])
        ax.plot(closed[:, a], closed[:, b], ":", color="k", linewidth=1.2,
                label="square the person aims along")
        t = actual.k * exp.dt
        distance = distance_to_polygon(actual["ee_pos"], square.corners)
        dist_ax.plot(t, 1e3 * distance, linewidth=0.8)
        for lap in range(1, int(t[-1] // square.period_s) + 1):
            dist_ax.axvline(lap * square.period_s, color="0.6", linewidth=0.6)
        dist_ax.set_xlabel("time (s); lines: laps")
        dist_ax.set_ylabel("distance from the square (mm)")
    axis = "xyz"
    ax.set_xlabel(f"{axis[a]} (m)")
    ax.set_ylabel(f"{axis[b]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, frameon=False,
              ncol=2)
    _finish(fig, exp, f"end-effector path ({aname})", path, dpi)
    return ""


def draw_deflection(exp: Experiment, channels: dict[str, Channel], path: Path,
                    dpi: int) -> str:
    """Each series elastic actuator's spring deflection, motor-side angle − N · link angle
    (N the gear ratio between the spring and the link, 1 without one)."""
    pair = _first_pair(exp, channels)
    if pair is None:
        return "no controller publishes a desired state next to the state it reads"
    controller, dname, aname = pair
    springs = springs_of(exp, controller)
    if not springs:
        return f"{controller} drives no series elastic actuator"
    actual = channels[aname]
    joints = joints_of(exp, controller, actual["q"].shape[1])
    fig, axes = _panels(len(springs))
    for ax, (motor, link, ratio) in zip(axes, springs, strict=True):
        deflection = actual["q"][:, motor] - ratio * actual["q"][:, link]
        geared = "" if ratio == 1.0 else f"{ratio:g}·"
        ax.plot(actual.k * exp.dt, np.degrees(deflection), linewidth=0.9,
                label=f"{joints[motor].name} − {geared}{joints[link].name}")
        ax.axhline(0.0, color="0.6", linewidth=0.6)
        ax.set_ylabel(f"{joints[link].name} spring (deg)")
        ax.legend(**_LEGEND)
    axes[-1].set_xlabel("time (s)")
    _finish(fig, exp, f"spring deflections ({aname})", path, dpi)
    return ""


def _force_panels(channels: dict[str, Channel]) -> list[tuple[str, str, list[tuple[str, Any]]]]:
    """(channel, unit, [(label, values)]) of each force or torque channel: the norm of a
    Wrench's force, a NamedVector's ``force_n`` and ``*_torque_nm`` entries."""
    panels = []
    for name, channel in sorted(channels.items()):
        if len(channel) == 0:
            continue
        if channel.type == "Wrench":
            panels.append((name, "N", [("|force|", np.linalg.norm(channel["force"], axis=1))]))
        elif channel.type == "NamedVector":
            names = list(channel["names"][0])
            shown = [x for x in names if x == "force_n" or x.endswith(TORQUE_SUFFIX)]
            if shown:
                panels.append((name, "N" if "force_n" in names else "N·m",
                               [(x, channel["values"][:, names.index(x)]) for x in shown]))
    return panels


def draw_forces(exp: Experiment, channels: dict[str, Channel], path: Path, dpi: int) -> str:
    """Interaction forces and torques over time, each against its target where the channel
    carries one (an entry ``target_X`` beside X)."""
    panels = _force_panels(channels)
    if not panels:
        return "no force or torque channel (a Wrench, or a NamedVector with force_n or " \
            "*_torque_nm entries)"
    fig, axes = _panels(len(panels), height=2.2)
    for ax, (name, unit, series) in zip(axes, panels, strict=True):
        channel = channels[name]
        names = list(channel["names"][0]) if channel.type == "NamedVector" else []
        for label, values in series:
            (line,) = ax.plot(channel.k * exp.dt, values, linewidth=0.8, label=label)
            if f"target_{label}" in names:
                target = channel["values"][:, names.index(f"target_{label}")]
                ax.plot(channel.k * exp.dt, target, "--", color="k", linewidth=1.0,
                        label=f"target {label}")
        ax.axhline(0.0, color="0.6", linewidth=0.6)
        ax.set_ylabel(f"{name} ({unit})", fontsize=8)
        ax.legend(**_LEGEND)
    axes[-1].set_xlabel("time (s)")
    _finish(fig, exp, "interaction forces and torques", path, dpi)
    return ""


def _prediction_series(exp: Experiment, channels: dict[str, Channel], name: str
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(t of the predicted state, prediction, variance, actual state) of a GP's one-step
    predictions that have a model (finite) and whose successor state is recorded."""
    pairs = getattr(channels, "prediction_pairs", {}).get(name)
    if pairs is not None:  # paired before the recording was thinned
        pred = channels.get(f"{name}.prediction")
        if not pairs or pred is None:
            return None
        n = sum(1 for x in pred["names"][0] if x.startswith("q_next["))
        t = np.array([p[0] for p in pairs])
        rows = np.array([p[1] for p in pairs])
        return t, rows[:, :n], np.maximum(rows[:, n:2 * n], 0.0), np.array([p[2] for p in pairs])
    link = next((lk for lk in exp.inputs_of(name) if lk.dst_port == "state"), None)
    pred, seen = channels.get(f"{name}.prediction"), channels.get(f"{name}.in.state")
    actual = channels.get(link.key) if link else None
    if pred is None or seen is None or actual is None:
        return None
    n = sum(1 for x in pred["names"][0] if x.startswith("q_next["))
    source = dict(zip(seen.k.tolist(), seen["values"][:, 0].astype(int).tolist(), strict=True))
    row_of = {int(k): i for i, k in enumerate(actual.k)}
    rows, after = [], []
    for i, k in enumerate(pred.k.tolist()):
        s = source.get(k, -1)
        if s >= 0 and s + 1 in row_of and np.all(np.isfinite(pred["values"][i])):
            rows.append(i)
            after.append(row_of[s + 1])
    if not rows:
        return None
    values = pred["values"][rows]
    return (actual.k[after] * exp.dt, values[:, :n], np.maximum(values[:, n:2 * n], 0.0),
            actual["q"][after])


def draw_prediction(exp: Experiment, channels: dict[str, Channel], path: Path,
                    dpi: int) -> str:
    """Each GP's prediction of q(k+1) with its ±2σ band against the state that followed,
    and the prediction error inside the same band."""
    gps = [name for name, part in exp.participants.items()
           if "prediction" in part.ports.outputs and "state" in part.ports.inputs]
    if not gps:
        return "no participant publishes a prediction"
    series = _prediction_series(exp, channels, gps[0])
    if series is None:
        return f"{gps[0]} made no prediction that a recorded state can be compared with"
    t, mean, var, actual = series
    n = mean.shape[1]
    pair = _first_pair(exp, channels)
    joints = joints_of(exp, pair[0], n) if pair else joints_of(exp, gps[0], n)
    fig, axes = _panels(2 * n, height=1.8)
    deg = 180.0 / np.pi
    band = 2.0 * np.sqrt(var)
    for j in range(n):
        ax, err_ax = axes[2 * j], axes[2 * j + 1]
        ax.fill_between(t, deg * (mean[:, j] - band[:, j]), deg * (mean[:, j] + band[:, j]),
                        color="C1", alpha=0.3, linewidth=0, label="±2σ")
        ax.plot(t, deg * actual[:, j], color="k", linewidth=0.9, label="actual q(k+1)")
        ax.plot(t, deg * mean[:, j], "--", color="C1", linewidth=0.9, label="predicted")
        ax.set_ylabel(f"{joints[j].name} (deg)")
        err_ax.fill_between(t, -1e3 * band[:, j], 1e3 * band[:, j], color="C1", alpha=0.3,
                            linewidth=0, label="±2σ")
        err_ax.plot(t, 1e3 * (mean[:, j] - actual[:, j]), linewidth=0.7, color="C0",
                    label="predicted − actual")
        err_ax.set_ylabel(f"{joints[j].name} error (mrad)", fontsize=8)
        ax.legend(**_LEGEND)
        err_ax.legend(**_LEGEND)
    axes[-1].set_xlabel("time (s)")
    _finish(fig, exp, f"{gps[0]}: one-step prediction", path, dpi)
    return ""


_CURRENT = re.compile(r"^i(\[\d+\])?$")
_VOLTAGE = re.compile(r"^V(_applied)?(\[\d+\])?$")


def motor_channels(channels: dict[str, Channel]) -> dict[str, tuple[list[int], list[int]]]:
    """Channels carrying motor currents ``i``/``i[n]`` and voltages ``V_applied`` (an FMU's
    status outputs), with the columns of each: {channel: (current columns, voltage columns)}."""
    out = {}
    for name, channel in sorted(channels.items()):
        if channel.type != "NamedVector" or len(channel) == 0:
            continue
        names = list(channel["names"][0])
        current = [i for i, x in enumerate(names) if _CURRENT.match(x)]
        voltage = [i for i, x in enumerate(names) if _VOLTAGE.match(x)]
        if current and voltage:
            out[name] = (current, voltage)
    return out


def draw_motor(exp: Experiment, channels: dict[str, Channel], path: Path, dpi: int) -> str:
    """Motor voltage and current of each motor channel, one instance per line."""
    motors = motor_channels(channels)
    if not motors:
        return "no motor channels (a NamedVector with the current i and voltage V_applied " \
            "of an FMU's status output)"
    fig, axes = _panels(2 * len(motors), height=1.9)
    for m, (name, (current, voltage)) in enumerate(motors.items()):
        channel = channels[name]
        names = list(channel["names"][0])
        t = channel.k * exp.dt
        v_ax, i_ax = axes[2 * m], axes[2 * m + 1]
        for col in voltage:
            v_ax.plot(t, channel["values"][:, col], linewidth=0.8, label=names[col])
        for col in current:
            i_ax.plot(t, channel["values"][:, col], linewidth=0.8, label=names[col])
        v_ax.set_ylabel(f"{name}\nvoltage (V)", fontsize=8)
        i_ax.set_ylabel(f"{name}\ncurrent (A)", fontsize=8)
        for ax in (v_ax, i_ax):
            ax.axhline(0.0, color="0.6", linewidth=0.6)
            ax.legend(**_LEGEND)
    axes[-1].set_xlabel("time (s)")
    _finish(fig, exp, "motor voltage and current", path, dpi)
    return ""


DRAW: dict[str, Callable[[Experiment, dict[str, Channel], Path, int], str]] = {
    "tracking": draw_tracking, "path": draw_path, "deflection": draw_deflection,
    "forces": draw_forces, "prediction": draw_prediction, "motor": draw_motor,
}


def draw_figures(exp: Experiment, channels: dict[str, Channel], out_dir: Path, *,
                 fmt: str = "png", dpi: int = DEFAULT_DPI, stride: int = 1
                 ) -> tuple[dict[str, str], dict[str, str]]:
    """Draw every figure the run's channels allow into ``out_dir`` as NAME.fmt; returns
    ({figure: file name}, {figure: why it was not drawn}). ``stride`` > 1 says the channels
    hold every stride-th step (ThinnedRecording), which each figure's caption then says."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    drawn, skipped = {}, {}
    token = _THINNING.set(f"every {_ordinal(stride)} step shown" if stride > 1 else "")
    try:
        for name in FIGURES:
            path = out_dir / f"{name}.{fmt}"
            why = DRAW[name](exp, channels, path, dpi)
            if why:
                skipped[name] = why
            else:
                drawn[name] = path.name
    finally:
        _THINNING.reset(token)
    return drawn, skipped


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def thinned_recording(exp: Experiment, path: Path) -> tuple[dict[str, Channel], int]:
    """(channels, stride): a recording thinned for figures, read window by window."""
    stride = figure_stride(recorded_rows(path))
    thinned = ThinnedRecording(exp, stride)
    for window in read_windows(path):
        thinned.feed(window)
    return thinned.result(), stride


def run_experiment(folder: Path) -> Experiment:
    """The experiment a run folder ran (experiment.resolved.toml).

    A model path in the experiment is relative to the experiment file, so the file is read
    against the folder of the source summary.json names, where that still exists.
    """
    folder = Path(folder)
    resolved = folder / "experiment.resolved.toml"
    text = resolved.read_text(encoding="utf-8")
    source = str(resolved)
    base_dir = folder.resolve()
    try:
        source = json.loads((folder / "summary.json").read_text())["source"]
        if Path(source).parent.is_dir():
            base_dir = Path(source).resolve().parent
    except (OSError, KeyError, TypeError, json.JSONDecodeError):
        pass
    raw = tomllib.loads(text)
    raw.pop("resolved", None)  # what cosim wrote about the run, not part of the experiment
    return parse_experiment(raw, base_dir=base_dir, source=source)


def plot_run(folder: Path, *, fmt: str = "png", dpi: int = DEFAULT_DPI,
             out: Path | None = None) -> tuple[dict[str, str], dict[str, str]]:
    """Redraw a run folder's figures into ``out`` (default: the run folder), from the
    recording thinned as the run's own figures were."""
    exp = run_experiment(folder)
    channels, stride = thinned_recording(exp, Path(folder))
    return draw_figures(exp, channels, Path(out) if out else Path(folder), fmt=fmt, dpi=dpi,
                        stride=stride)
