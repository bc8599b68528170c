"""The "human" participant kind: a contact surface, a guiding person or a leg in a cuff."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco

from services.controllers.trajectories import PLANES
from services.human.contact import CylinderWall, PlaneSurface, SpringDamperContact
from services.human.guide import GuidingHand, SquarePath, Tremor
from services.human.leg import (
    SUBJECTS,
    Cuff,
    ElasticModule,
    FourierGait,
    HumanLeg,
    winter_segments,
)
from services.human.participant import (
    ContactInteraction,
    GuideInteraction,
    HumanParticipant,
    LegInteraction,
    SiteKinematics,
)
from services.human.sensing import NoisyForceSensor, participant_rng
from services.plant_mujoco.kind import read_model
from services.registry import BuildContext, Kind, PortTable
from services.runtime.params import TableReader, join

MODELS = ("contact", "guide", "leg")
SHAPES = ("plane", "cylinder")


@dataclass(frozen=True, slots=True)
class SurfaceParams:
    shape: str
    point: tuple[float, ...]       # plane: a point on it; cylinder: a point on the axis
    normal: tuple[float, ...]      # plane: outward normal; cylinder: the axis
    radius: float = 0.0
    material: str = "outside"


@dataclass(frozen=True, slots=True)
class ContactParams:
    surface: SurfaceParams
    stiffness: float
    damping: float
    friction: float
    slip_speed: float
    sensor_noise: float
    target_force: float | None


@dataclass(frozen=True, slots=True)
class GuideParams:
    center: tuple[float, ...]
    side: float
    period_s: float
    plane: str
    stiffness: float
    damping: float
    reaction_delay_steps: int
    effort_cv: float
    tremor_rms: float
    tremor_band: tuple[float, float]
    tremor_components: int
    sensor_noise: float


@dataclass(frozen=True, slots=True)
class LegParams:
    subject: str
    stride_s: float
    harmonics: int
    amplitude_scale: float
    muscle_kp: float
    muscle_kd: float
    cuff_stiffness: tuple[float, ...]
    cuff_damping: tuple[float, ...]
    joints: tuple[str, ...]
    joint_index: tuple[int, ...]
    motor_index: tuple[int, ...]
    sea_stiffness: float
    encoder_bits: int


@dataclass(frozen=True, slots=True)
class HumanParams:
    """Validated parameters of one human-interaction participant."""

    model: str
    robot_path: Path
    site: str
    interaction: ContactParams | GuideParams | LegParams | None


def parse(reader: TableReader, ctx: BuildContext) -> HumanParams:
    model = reader.string("model", choices=MODELS)
    path, mj_model = read_model(reader, "robot", ctx)
    interaction: ContactParams | GuideParams | LegParams | None = None
    site = ""
    if model in ("contact", "guide"):
        site = reader.string("site", "ee")
        if mj_model is not None and mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE,
                                                      site) < 0:
            sites = [mj_model.site(i).name for i in range(mj_model.nsite)]
            reader.problems.add(join(reader.path, "site"),
                                f"no site {site!r} in {path.name}; sites: "
                                f"{', '.join(sites) or '(none)'}")
        interaction = _contact(reader) if model == "contact" else _guide(reader, ctx)
    elif model == "leg":
        interaction = _leg(reader, mj_model, path)
    return HumanParams(model=model, robot_path=path, site=site, interaction=interaction)


def _force_law(reader: TableReader) -> tuple[float, float]:
    return (reader.number("stiffness", minimum=0.0), reader.number("damping", 0.0, minimum=0.0))


def _contact(reader: TableReader) -> ContactParams:
    stiffness, damping = _force_law(reader)
    friction = reader.number("friction", 0.0, minimum=0.0)
    slip_speed = reader.number("slip_speed", 1e-3, exclusive_minimum=0.0)
    noise = reader.number("sensor_noise", 0.0, minimum=0.0)
    target = reader.number("target_force", None, minimum=0.0)
    if not reader.has("surface"):
        reader.table_of("surface")  # records "required key is missing"
    surface = _surface(reader.table_of("surface"))
    return ContactParams(surface, stiffness, damping, friction, slip_speed, noise, target)


def _surface(table: TableReader) -> SurfaceParams:
    shape = table.string("shape", choices=SHAPES)
    if shape == "cylinder":
        center = table.vector("center", length=3)
        axis = table.vector("axis", length=3)
        radius = table.number("radius", exclusive_minimum=0.0)
        material = table.string("material", "outside", choices=CylinderWall.MATERIALS)
        _nonzero(table, "axis", axis)
        table.done()
        return SurfaceParams(shape, center, axis, radius, material)
    point = table.vector("point", length=3)
    normal = table.vector("normal", length=3)
    _nonzero(table, "normal", normal)
    table.done()
    return SurfaceParams(shape, point, normal)


def _nonzero(table: TableReader, key: str, vector: tuple[float, ...]) -> None:
    if isinstance(vector, tuple) and len(vector) == 3 and not any(vector):
        table.problems.add(join(table.path, key), "must not be the zero vector")


def _guide(reader: TableReader, ctx: BuildContext) -> GuideParams:
    stiffness, damping = _force_law(reader)
    path = reader.table_of("path")
    center = path.vector("center", length=3)
    side = path.number("side", 0.1, exclusive_minimum=0.0)
    period = path.number("period", exclusive_minimum=0.0)
    plane = path.string("plane", "xz", choices=PLANES)
    path.done()
    delay_s = reader.number("reaction_delay", 0.0, minimum=0.0)
    effort_cv = reader.number("effort_cv", 0.0, minimum=0.0)
    tremor = reader.table_of("tremor", None)
    rms = tremor.number("rms", 0.0, minimum=0.0)
    low = tremor.number("low", 8.0, exclusive_minimum=0.0)
    high = tremor.number("high", 12.0, exclusive_minimum=0.0)
    components = tremor.integer("components", 8, minimum=1)
    if isinstance(low, float) and isinstance(high, float) and low > high:
        tremor.problems.add(join(tremor.path, "high"), f"must be >= low ({low}), got {high}")
    tremor.done()
    noise = reader.number("sensor_noise", 0.0, minimum=0.0)
    return GuideParams(center, side, period, plane, stiffness, damping,
                       round(delay_s / ctx.dt), effort_cv, rms, (low, high), components, noise)


def _leg(reader: TableReader, mj_model: mujoco.MjModel | None, path: Path) -> LegParams:
    subject = reader.string("subject", choices=sorted(SUBJECTS))
    stride = reader.number("stride", 1.1, exclusive_minimum=0.0)
    harmonics = reader.integer("harmonics", 4, minimum=1)
    scale = reader.number("amplitude_scale", 1.0, minimum=0.0)
    kp = reader.number("muscle_kp", 400.0, minimum=0.0)
    kd = reader.number("muscle_kd", 40.0, minimum=0.0)
    cuff_k = reader.vector("cuff_stiffness", length=2, minimum=0.0)
    cuff_d = reader.vector("cuff_damping", (1.0, 1.0), length=2, minimum=0.0)
    joints = _names(reader, "joints", ("hip", "knee"))
    motors = _names(reader, "motor_joints", ("hip_motor", "knee_motor"))
    sea = reader.number("sea_stiffness", 60.2, exclusive_minimum=0.0)
    bits = reader.integer("encoder_bits", 12, minimum=1)
    joint_index: list[int] = []
    motor_index: list[int] = []
    if mj_model is not None:
        for key, names, out in (("joints", joints, joint_index),
                                ("motor_joints", motors, motor_index)):
            for i, name in enumerate(names):
                jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)
                if jid < 0:
                    valid = [mj_model.joint(j).name for j in range(mj_model.njnt)]
                    reader.problems.add(join(join(reader.path, key), i),
                                        f"no joint {name!r} in {path.name}; joints: "
                                        f"{', '.join(valid)}")
                else:
                    out.append(int(mj_model.jnt_qposadr[jid]))
    return LegParams(subject, stride, harmonics, scale, kp, kd, cuff_k, cuff_d, joints,
                     tuple(joint_index), tuple(motor_index), sea, bits)


def _names(reader: TableReader, key: str, default: tuple[str, str]) -> tuple[str, ...]:
    value = reader.raw(key, list(default))
    if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, str) for v in value)):
        reader.problems.add(join(reader.path, key), f"expected 2 joint names, got {value!r}")
        return default
    return tuple(value)


def ports(params: HumanParams) -> PortTable:
    outputs = (LegInteraction.outputs if params.model == "leg" else ContactInteraction.outputs)
    return PortTable(inputs=HumanParticipant.inputs, outputs=outputs, feedthrough=True)


def build(params: HumanParams, ctx: BuildContext) -> HumanParticipant:
    p = params.interaction
    if isinstance(p, ContactParams):
        s = p.surface
        surface = (CylinderWall(s.point, s.normal, s.radius, s.material)
                   if s.shape == "cylinder" else PlaneSurface(s.point, s.normal))
        law = SpringDamperContact(surface, p.stiffness, p.damping, p.friction, p.slip_speed)
        sensor = NoisyForceSensor(p.sensor_noise, participant_rng(ctx.seed, ctx.name, "sensor"))
        return HumanParticipant(ContactInteraction(
            SiteKinematics(str(params.robot_path), params.site), law, sensor, p.target_force))
    if isinstance(p, GuideParams):
        path = SquarePath(p.center, p.side, p.period_s, p.plane)
        tremor = Tremor(p.tremor_rms, *p.tremor_band, p.tremor_components,
                        participant_rng(ctx.seed, ctx.name, "tremor"))
        hand = GuidingHand(path, p.stiffness, p.damping, p.reaction_delay_steps, p.effort_cv,
                           tremor, ctx.dt, ctx.steps, participant_rng(ctx.seed, ctx.name, "effort"))
        sensor = NoisyForceSensor(p.sensor_noise, participant_rng(ctx.seed, ctx.name, "sensor"))
        return HumanParticipant(GuideInteraction(
            SiteKinematics(str(params.robot_path), params.site), hand, sensor))
    if isinstance(p, LegParams):
        gait = FourierGait(p.stride_s, p.harmonics, p.amplitude_scale)
        leg = HumanLeg(winter_segments(SUBJECTS[p.subject]), gait, p.muscle_kp, p.muscle_kd,
                       ctx.dt)
        return HumanParticipant(LegInteraction(
            leg, Cuff(p.cuff_stiffness, p.cuff_damping), ElasticModule(p.sea_stiffness,
                                                                       p.encoder_bits),
            p.joints, p.joint_index, p.motor_index))
    raise ValueError(f"{ctx.name}: no interaction model (parse reported this)")


KIND = Kind(
    name="human",
    summary="human interaction: contact surface, a person guiding the arm, a leg in a cuff",
    parse=parse,
    ports=ports,
    build=build,
)
