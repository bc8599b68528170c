"""The "controller" participant kind: a control law, its model and its reference trajectory."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from services.controllers.actuation import Actuation, actuation_of
from services.controllers.dynamics import ArmDynamics
from services.controllers.laws import LAWS, MotorVoltageModel
from services.controllers.service import ControllerParticipant
from services.controllers.trajectories import (
    PLANES,
    JointSinusoid,
    SampledJointMotion,
    SampledTrajectory,
    TaskCircle,
)
from services.human.leg import FourierGait
from services.plant_mujoco.kind import read_model, read_vector
from services.registry import BuildContext, Kind, PortTable
from services.runtime.params import TableReader, join

TRAJECTORY_TYPES = ("sinusoid", "circle", "gait")
# Points of the circle tested against the arm's reach in parse; the full IK check is in build.
_REACH_SAMPLES = 360


@dataclass(frozen=True, slots=True)
class SinusoidParams:
    offset: tuple[float, ...]
    amplitude: tuple[float, ...]
    frequency_hz: tuple[float, ...]
    phase: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class CircleParams:
    center: tuple[float, ...]
    radius: float
    period_s: float
    start_angle_rad: float
    plane: str
    initial_guess: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class GaitParams:
    """The hip-knee walking curves of services.human.leg.FourierGait on two joints."""

    stride_s: float
    harmonics: int
    amplitude_scale: float
    phase: float
    dofs: tuple[int, ...]               # dof of the hip and of the knee
    copies: tuple[tuple[int, int], ...]  # (rotor dof, its link dof) of each SEA


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Validated parameters of one controller participant."""

    law: str
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    model_path: Path
    mass_error: float
    ee_site: str
    trajectory: SinusoidParams | CircleParams | GaitParams | None
    motor: MotorParams | None = None
    actuation: Actuation | None = None


@dataclass(frozen=True, slots=True)
class MotorParams:
    """The motor model a voltage law maps torque through (see laws.MotorVoltageModel).

    Defaults: maxon EC 45 flat 70 W, 24 V winding (R 0.573 Ω, K_t 40.4 mN·m/A, rotor
    181 g·cm²; maxon catalogue data sheet) behind a 160:1, 75 % gearhead, the sizing of the
    built-in dc_motor FMU (plant_fmu/); armature = η J_m N² = 0.3475 kg·m².
    """

    resistance: float = 0.573
    torque_constant: float = 0.0404
    back_emf_constant: float = 0.0404
    gear_ratio: float = 160.0
    efficiency: float = 0.75
    voltage_limit: float = 24.0
    armature: tuple[float, ...] = ()


def parse(reader: TableReader, ctx: BuildContext) -> ControllerParams:
    law = reader.string("law", "computed_torque", choices=LAWS)
    law_class = LAWS.get(law)
    path, mj_model = read_model(reader, "model", ctx)
    mass_error = reader.number("mass_error", 0.0, exclusive_minimum=-1.0)
    ee_site = reader.string("ee_site", "ee")
    dynamics = None
    if mj_model is not None:
        try:
            dynamics = ArmDynamics(path, 0.0, ee_site)
        except ValueError as exc:  # the site is missing: say so where the site is named
            reader.problems.add(join(reader.path, "ee_site"), str(exc))
        except Exception as exc:  # pinocchio's parser errors are RuntimeErrors of many sorts
            reader.problems.add(join(reader.path, "model"), f"pinocchio cannot load it: {exc}")
    # The joint count comes from MuJoCo so that gains are still checked when only the site
    # (or pinocchio) is the problem.
    n = mj_model.nv if mj_model is not None else None
    actuation = _check_actuation(reader, law, mj_model)
    kp = read_vector(reader, "kp", law_class.default_kp if law_class else 0.0, n)
    kd = read_vector(reader, "kd", law_class.default_kd if law_class else 0.0, n)
    for key, gains in (("kp", kp), ("kd", kd)):
        if any(g < 0.0 for g in gains):
            reader.problems.add(join(reader.path, key), f"gains must be >= 0, got {list(gains)}")
    motor = None
    if getattr(law_class, "command_mode", "torque") == "voltage":
        motor = _parse_motor(reader.table_of("motor", {}), n)
    elif reader.has("motor"):
        reader.raw("motor")
        reader.problems.add(join(reader.path, "motor"),
                            f"only voltage laws ({', '.join(_voltage_laws())}) use a motor model")
    trajectory = None
    if not reader.has("trajectory"):
        reader.table_of("trajectory")  # records "required key is missing"
    else:
        trajectory = _parse_trajectory(reader.table_of("trajectory"), n, dynamics, mj_model,
                                       actuation)
    return ControllerParams(
        law=law,
        kp=kp,
        kd=kd,
        model_path=path,
        mass_error=mass_error,
        ee_site=ee_site,
        trajectory=trajectory,
        motor=motor,
        actuation=actuation,
    )


def _check_actuation(reader: TableReader, law: str, model: mujoco.MjModel | None
                     ) -> Actuation | None:
    """The model's actuation, with a problem at ``law`` when the law cannot drive it."""
    if model is None:
        return None
    try:
        actuation = actuation_of(model)
    except ValueError as exc:
        reader.problems.add(join(reader.path, "model"), str(exc))
        return None
    needs = getattr(LAWS.get(law), "needs_actuation", False)
    series = [name for name, cls in LAWS.items() if getattr(cls, "needs_actuation", False)]
    if needs and not actuation.series_elastic:
        reader.problems.add(join(reader.path, "law"),
                            f"{law!r} drives links through series elastic actuators; this model"
                            f" has {actuation.nu} actuators with springs {actuation.stiffness}")
    elif not needs and law in LAWS and (actuation.nu != actuation.nv
                                        or any(actuation.stiffness)):
        # One torque per joint would be refused by the plant on every step.
        reader.problems.add(join(reader.path, "law"),
                            f"{law!r} gives one torque per joint, but this model has "
                            f"{actuation.nu} actuators on {actuation.nv} joints; for series "
                            f"elastic actuators use {', '.join(series)}")
    return actuation


def _voltage_laws() -> list[str]:
    return [name for name, cls in LAWS.items() if getattr(cls, "command_mode", "") == "voltage"]


def _parse_motor(table: TableReader, n: int | None) -> MotorParams:
    defaults = MotorParams()
    numbers = {}
    for key in ("resistance", "torque_constant", "back_emf_constant", "gear_ratio",
                "voltage_limit"):
        numbers[key] = table.number(key, getattr(defaults, key), exclusive_minimum=0.0)
    numbers["efficiency"] = table.number("efficiency", defaults.efficiency,
                                         exclusive_minimum=0.0, maximum=1.0)
    default_armature = (numbers["efficiency"] * 181e-7 * numbers["gear_ratio"] ** 2
                        if isinstance(numbers["gear_ratio"], float) else 0.0)
    armature = read_vector(table, "armature", default_armature, n)
    if any(a < 0.0 for a in armature):
        table.problems.add(join(table.path, "armature"), f"must be >= 0, got {list(armature)}")
    table.done()
    return MotorParams(armature=armature, **numbers)


def _parse_trajectory(
    table: TableReader, n: int | None, dynamics: ArmDynamics | None,
    model: mujoco.MjModel | None = None, actuation: Actuation | None = None,
) -> SinusoidParams | CircleParams | GaitParams | None:
    kind = table.string("type", choices=TRAJECTORY_TYPES)
    result: SinusoidParams | CircleParams | GaitParams | None = None
    if kind == "sinusoid":
        # Amplitude and frequency are required: a default motion would be a guess at what the
        # experiment wanted. raw() without a default records the missing key.
        for key in ("amplitude", "frequency"):
            if not table.has(key):
                table.raw(key)
        result = SinusoidParams(
            offset=read_vector(table, "offset", 0.0, n),
            amplitude=read_vector(table, "amplitude", 0.0, n),
            frequency_hz=read_vector(table, "frequency", 0.0, n),
            phase=read_vector(table, "phase", 0.0, n),
        )
    elif kind == "circle":
        center = table.vector("center", length=3)
        radius = table.number("radius", exclusive_minimum=0.0)
        period = table.number("period", exclusive_minimum=0.0)
        start_angle = table.number("start_angle", 0.0)
        plane = table.string("plane", "xz", choices=PLANES)
        initial_guess = read_vector(table, "initial_guess", 0.5, n)
        result = CircleParams(
            center=tuple(center) if isinstance(center, tuple) else (),
            radius=radius if isinstance(radius, float) else 0.0,
            period_s=period if isinstance(period, float) else 0.0,
            start_angle_rad=start_angle,
            plane=plane,
            initial_guess=initial_guess,
        )
        _check_reach(table, result, dynamics)
    elif kind == "gait":
        result = _parse_gait(table, model, actuation)
    table.done()
    return result


def _parse_gait(table: TableReader, model: mujoco.MjModel | None,
                actuation: Actuation | None) -> GaitParams:
    stride = table.number("stride", 1.1, exclusive_minimum=0.0)
    harmonics = table.integer("harmonics", 4, minimum=1)
    scale = table.number("amplitude_scale", 1.0, minimum=0.0)
    phase = table.number("phase", 0.0)
    names = table.raw("joints", ["hip", "knee"])
    where = join(table.path, "joints")
    dofs: list[int] = []
    if not (isinstance(names, list) and len(names) == 2
            and all(isinstance(x, str) for x in names)):
        table.problems.add(where, f"expected the hip and knee joint names, got {names!r}")
    elif model is not None:
        for i, name in enumerate(names):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                valid = [model.joint(j).name for j in range(model.njnt)]
                table.problems.add(join(where, i),
                                   f"no joint {name!r}; joints: {', '.join(valid)}")
            else:
                dofs.append(int(model.jnt_dofadr[jid]))
    copies: tuple[tuple[int, int], ...] = ()
    if actuation is not None:
        copies = tuple((m, lk) for m, lk in zip(actuation.motor, actuation.link, strict=True)
                       if m != lk)
        covered = sorted([*dofs, *(m for m, _ in copies)])
        if len(dofs) == 2 and (covered != list(range(actuation.nv))
                               or any(lk not in dofs for _, lk in copies)):
            table.problems.add(where, f"the gait joints {names} and their series elastic "
                               f"rotors must be all {actuation.nv} joints of the model")
    return GaitParams(stride, harmonics, scale, phase, tuple(dofs), copies)


def _check_reach(table: TableReader, circle: CircleParams, dynamics: ArmDynamics | None) -> None:
    """Report a circle that leaves the annulus the arm's links can reach (cheap, necessary)."""
    reach = dynamics.reach() if dynamics is not None else None
    if reach is None or len(circle.center) != 3 or circle.plane not in PLANES:
        return
    if not (circle.radius > 0.0 and all(map(math.isfinite, circle.center))):
        return
    base, inner, outer = reach
    a, b = PLANES[circle.plane]
    theta = circle.start_angle_rad + np.linspace(0.0, 2.0 * math.pi, _REACH_SAMPLES, endpoint=False)
    points = np.tile(np.asarray(circle.center), (_REACH_SAMPLES, 1))
    points[:, a] += circle.radius * np.cos(theta)
    points[:, b] += circle.radius * np.sin(theta)
    distance = np.linalg.norm(points - base, axis=1)
    outside = np.flatnonzero((distance > outer) | (distance < inner))
    if outside.size:
        i = int(outside[0])
        table.problems.add(
            table.path,
            f"the circle leaves the arm's reach: its point {np.round(points[i], 4).tolist()} m "
            f"is {distance[i]:.4f} m from the base {base.tolist()}, but the site can only be "
            f"{inner:.4f} to {outer:.4f} m away; move the center or shrink the radius",
        )


def ports(params: ControllerParams) -> PortTable:
    return PortTable(
        inputs=ControllerParticipant.inputs,
        outputs=ControllerParticipant.outputs,
        feedthrough=True,
    )


def build_trajectory(
    params: SinusoidParams | CircleParams | GaitParams, ctx: BuildContext,
    dynamics: ArmDynamics,
) -> SampledTrajectory:
    """The trajectory for the whole run; a circle is solved (and fully checked) here."""
    if isinstance(params, GaitParams):
        gait = FourierGait(params.stride_s, params.harmonics, params.amplitude_scale,
                           params.phase)
        return SampledJointMotion(gait, params.dofs, dict(params.copies), dt=ctx.dt,
                                  steps=ctx.steps, dynamics=dynamics)
    if isinstance(params, SinusoidParams):
        return JointSinusoid(
            params.offset,
            params.amplitude,
            params.frequency_hz,
            params.phase,
            dt=ctx.dt,
            steps=ctx.steps,
            dynamics=dynamics,
        )
    return TaskCircle(
        params.center,
        params.radius,
        params.period_s,
        dt=ctx.dt,
        steps=ctx.steps,
        dynamics=dynamics,
        initial_guess=params.initial_guess,
        plane=params.plane,
        start_angle_rad=params.start_angle_rad,
    )


def build(params: ControllerParams, ctx: BuildContext) -> ControllerParticipant:
    if params.trajectory is None:
        raise ValueError(f"{ctx.name}: no trajectory (parse reported this)")
    dynamics = ArmDynamics(params.model_path, params.mass_error, params.ee_site)
    law_class = LAWS[params.law]
    if params.motor is not None:
        m = params.motor
        motor = MotorVoltageModel(m.resistance, m.torque_constant, m.back_emf_constant,
                                  m.gear_ratio, m.efficiency, m.voltage_limit, m.armature,
                                  dynamics.nv)
        law = law_class(params.kp, params.kd, dynamics, motor=motor)
    elif getattr(law_class, "needs_actuation", False):
        law = law_class(params.kp, params.kd, dynamics, actuation=params.actuation)
    else:
        law = law_class(params.kp, params.kd, dynamics)
    return ControllerParticipant(law, build_trajectory(params.trajectory, ctx, dynamics))


KIND = Kind(
    name="controller",
    summary="joint-space control law (pd, computed_torque, their _voltage variants, "
    "sea_computed_torque) tracking a sinusoid, a task circle or a hip-knee gait",
    parse=parse,
    ports=ports,
    build=build,
)
