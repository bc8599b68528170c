"""Metrics of a run from its recording: tracking error, contact forces and torques, figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.config import Experiment
from orchestrator.recording import Channel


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


def _aligned(desired: Channel, actual: Channel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    common, i_d, i_a = np.intersect1d(desired.k, actual.k, return_indices=True)
    return common, i_d, i_a


def tracking_metrics(exp: Experiment, channels: dict[str, Channel]) -> dict[str, Any]:
    """Joint RMSE / max error (rad) and end-effector RMSE / max error (m), per controller."""
    out: dict[str, Any] = {}
    for controller, dname, aname in tracking_pairs(exp):
        if dname not in channels or aname not in channels:
            continue
        desired, actual = channels[dname], channels[aname]
        k, i_d, i_a = _aligned(desired, actual)
        if len(k) == 0:
            continue
        err = desired["q"][i_d] - actual["q"][i_a]
        ee = np.linalg.norm(desired["ee_pos"][i_d] - actual["ee_pos"][i_a], axis=1)
        out[controller] = {
            "compared_steps": int(len(k)),
            "joint_rmse_rad": np.sqrt(np.mean(err**2, axis=0)).tolist(),
            "joint_max_abs_error_rad": np.max(np.abs(err), axis=0).tolist(),
            "ee_rmse_m": float(np.sqrt(np.mean(ee**2))),
            "ee_max_error_m": float(np.max(ee)),
            "ee_final_error_m": float(ee[-1]),
        }
    return out


def plot_tracking(exp: Experiment, channels: dict[str, Channel], path: Path) -> bool:
    """Desired vs actual joint angles and end-effector path; False when there is nothing to plot."""
    pairs = [p for p in tracking_pairs(exp) if p[1] in channels and p[2] in channels]
    if not pairs:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controller, dname, aname = pairs[0]
    desired, actual = channels[dname], channels[aname]
    n = desired["q"].shape[1]
    fig, axes = plt.subplots(n + 2, 1, figsize=(8, 2.4 * (n + 2)), constrained_layout=True)
    for j in range(n):
        ax = axes[j]
        ax.plot(actual.k * exp.dt, actual["q"][:, j], label=f"{aname} q{j + 1}")
        ax.plot(desired.k * exp.dt, desired["q"][:, j], "--", label=f"desired q{j + 1}")
        ax.set_ylabel("rad")
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{exp.name}: {controller} tracking")
    axes[n - 1].set_xlabel("time (s)")
    ax = axes[n]
    ee_a, ee_d = actual["ee_pos"], desired["ee_pos"]
    ax.plot(ee_a[:, 0], ee_a[:, 2], label="actual end effector")
    ax.plot(ee_d[:, 0], ee_d[:, 2], "--", label="desired")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right", fontsize=8)
    k, i_d, i_a = _aligned(desired, actual)
    ax = axes[n + 1]
    ax.plot(k * exp.dt, 1000 * np.linalg.norm(ee_d[i_d] - ee_a[i_a], axis=1))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("end-effector error (mm)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _force_stats(force: np.ndarray) -> dict[str, float]:
    return {
        "mean_n": float(np.mean(force)),
        "rms_n": float(np.sqrt(np.mean(force**2))),
        "max_n": float(np.max(force)),
    }


def force_metrics(channels: dict[str, Channel]) -> dict[str, Any]:
    """Force statistics (N) of every recorded Wrench (norm of its force) and of every
    NamedVector carrying a ``force_n`` entry (a force sensor reading); where the reading also
    carries ``target_force_n``, the mean, mean absolute and RMS error of force − target."""
    out: dict[str, Any] = {}
    for name, channel in sorted(channels.items()):
        if len(channel) == 0:
            continue
        if channel.type == "Wrench":
            stats = _force_stats(np.linalg.norm(channel["force"], axis=1))
            out[name] = {"samples": len(channel), **stats}
        elif channel.type == "NamedVector" and "force_n" in channel["names"][0]:
            names = list(channel["names"][0])
            values = channel["values"]
            force = values[:, names.index("force_n")]
            entry: dict[str, Any] = {"samples": len(channel), **_force_stats(force)}
            if "target_force_n" in names:
                error = force - values[:, names.index("target_force_n")]
                entry["error_mean_n"] = float(np.mean(error))
                entry["error_mean_abs_n"] = float(np.mean(np.abs(error)))
                entry["error_rms_n"] = float(np.sqrt(np.mean(error**2)))
            out[name] = entry
    return out


TORQUE_SUFFIX = "_torque_nm"


def torque_metrics(channels: dict[str, Channel]) -> dict[str, Any]:
    """Torque statistics (N·m) of every NamedVector entry named ``*_torque_nm`` (the cuff's
    interaction torques and the elastic modules' readings of a leg): mean, RMS and max |τ|
    per entry, keyed by channel and then by the entry's name without the suffix."""
    out: dict[str, Any] = {}
    for name, channel in sorted(channels.items()):
        if len(channel) == 0 or channel.type != "NamedVector":
            continue
        names = list(channel["names"][0])
        entries = {}
        for i, entry in enumerate(names):
            if entry.endswith(TORQUE_SUFFIX):
                torque = channel["values"][:, i]
                entries[entry[: -len(TORQUE_SUFFIX)]] = {
                    "mean_nm": float(np.mean(torque)),
                    "rms_nm": float(np.sqrt(np.mean(torque**2))),
                    "max_abs_nm": float(np.max(np.abs(torque))),
                }
        if entries:
            out[name] = {"samples": len(channel), **entries}
    return out


def _force_panels(channels: dict[str, Channel]) -> list[tuple[str, str, np.ndarray,
                                                              list[tuple[str, np.ndarray]]]]:
    """(channel, unit, k, [(label, series)]) for each channel force_metrics or torque_metrics
    reads; an entry ``target_X`` of a NamedVector is drawn as the target of its entry X."""
    panels = []
    for name, channel in sorted(channels.items()):
        if len(channel) == 0:
            continue
        if channel.type == "Wrench":
            panels.append((name, "N", channel.k,
                           [("|force|", np.linalg.norm(channel["force"], axis=1))]))
            continue
        if channel.type != "NamedVector":
            continue
        names = list(channel["names"][0])
        unit = "N" if "force_n" in names else "N·m"
        shown = [x for x in names if x == "force_n" or x.endswith(TORQUE_SUFFIX)]
        if shown:
            panels.append((name, unit, channel.k,
                           [(x, channel["values"][:, names.index(x)]) for x in shown]))
    return panels


def plot_forces(exp: Experiment, channels: dict[str, Channel], path: Path) -> bool:
    """Force and torque channels over time, each entry next to its target where the channel
    carries one (``target_force_n``); False when the run has no such channel."""
    panels = _force_panels(channels)
    if not panels:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels)), squeeze=False,
                             constrained_layout=True)
    for ax, (name, unit, k, series) in zip(axes[:, 0], panels, strict=True):
        channel = channels[name]
        names = list(channel["names"][0]) if channel.type == "NamedVector" else []
        for label, values in series:
            (line,) = ax.plot(k * exp.dt, values, label=label)
            if f"target_{label}" in names:
                target = channel["values"][:, names.index(f"target_{label}")]
                ax.plot(k * exp.dt, target, "--", color=line.get_color(),
                        label=f"target {label}")
        ax.axhline(0.0, color="0.6", linewidth=0.6)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(unit)
        ax.legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(f"{exp.name}: {panels[0][0]}", fontsize=9)
    axes[-1, 0].set_xlabel("time (s)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def prediction_metrics(exp: Experiment, channels: dict[str, Channel]) -> dict[str, Any]:
    """One-step prediction error of every participant that publishes ``prediction``
    (q_next[j], var[j]) from a ``state`` input: against the state that actually followed,
    next to the error of the constant-velocity guess q + q̇·dt as a yardstick."""
    out: dict[str, Any] = {}
    for name, part in exp.participants.items():
        if "prediction" not in part.ports.outputs or "state" not in part.ports.inputs:
            continue
        link = next((lk for lk in exp.inputs_of(name) if lk.dst_port == "state"), None)
        pred, seen = channels.get(f"{name}.prediction"), channels.get(f"{name}.in.state")
        actual = channels.get(link.key) if link else None
        if pred is None or seen is None or actual is None:
            continue
        names = list(pred["names"][0])
        n = sum(1 for x in names if x.startswith("q_next["))
        values = pred["values"]
        source = dict(zip(seen.k.tolist(), seen["values"][:, 0].astype(int).tolist(),
                          strict=True))
        row_of = {int(k): i for i, k in enumerate(actual.k)}
        errors, guess_errors, stds = [], [], []
        for i, k in enumerate(pred.k.tolist()):
            s = source.get(k, -1)
            if s < 0 or s + 1 not in row_of or not np.all(np.isfinite(values[i])):
                continue
            now, after = row_of[s], row_of[s + 1]
            errors.append(values[i, :n] - actual["q"][after])
            guess = actual["q"][now] + actual["dq"][now] * exp.dt
            guess_errors.append(guess - actual["q"][after])
            stds.append(np.sqrt(np.maximum(values[i, n:2 * n], 0.0)))
        if not errors:
            out[name] = {"predicted_steps": 0}
            continue
        errors, guess_errors = np.array(errors), np.array(guess_errors)
        out[name] = {
            "predicted_steps": len(errors),
            "rmse_rad": np.sqrt(np.mean(errors**2, axis=0)).tolist(),
            "constant_velocity_rmse_rad": np.sqrt(np.mean(guess_errors**2, axis=0)).tolist(),
            "mean_predicted_std_rad": np.mean(stds, axis=0).tolist(),
        }
    return out
