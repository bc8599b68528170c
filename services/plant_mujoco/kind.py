"""The "mujoco" participant kind: reads a plant's TOML table, declares its ports, builds it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco

from services.plant_mujoco.plant import (
    BAD_COMMAND_POLICIES,
    COMMAND_MODES,
    MUJOCO_MAX_VALUE,
    MujocoPlant,
    check_model,
)
from services.registry import BuildContext, Kind, PortTable
from services.runtime.params import TableReader, join

MODELS_DIR = Path(__file__).resolve().parent / "models"


def builtin_models() -> list[str]:
    """Names of the MJCF models shipped with the package (``models/<name>.xml``)."""
    return sorted(path.stem for path in MODELS_DIR.glob("*.xml"))


def resolve_model(value: str, base_dir: Path) -> Path:
    """A built-in model name ("atdic_arm") or a path, relative paths from ``base_dir``."""
    builtin = MODELS_DIR / f"{value}.xml"
    if "/" not in value and "\\" not in value and builtin.is_file():
        return builtin
    path = Path(value).expanduser()
    return path if path.is_absolute() else base_dir / path


def read_model(
    reader: TableReader, key: str, ctx: BuildContext, default: str = "atdic_arm"
) -> tuple[Path, mujoco.MjModel | None]:
    """Read ``key`` as a model reference and load it; problems go to that key's path.

    Returns the resolved path and the loaded model, or None when it could not be loaded.
    """
    value = reader.string(key, default)
    where = join(reader.path, key)
    path = resolve_model(value, ctx.base_dir)
    if not path.is_file():
        reader.problems.add(
            where,
            f"no model file {str(path)!r} (from {value!r}); give a path relative to "
            f"{str(ctx.base_dir)!r} or a built-in model: {', '.join(builtin_models())}",
        )
        return path, None
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        reader.problems.add(where, f"MuJoCo cannot load {str(path)!r}: {exc}")
        return path, None
    return path, model


@dataclass(frozen=True, slots=True)
class MujocoParams:
    """Validated parameters of one MuJoCo plant."""

    model_path: Path
    torque_limit: tuple[float, ...]  # the command limit: N·m, or V when command_mode = voltage
    initial_q: tuple[float, ...]
    initial_dq: tuple[float, ...]
    ee_site: str
    on_bad_command: str
    substeps: int
    armature: tuple[float, ...] | None = None  # None: the model's own joint armature
    command_mode: str = "torque"


def parse(reader: TableReader, ctx: BuildContext) -> MujocoParams:
    path, model = read_model(reader, "model", ctx)
    if model is not None:
        try:
            check_model(model)
        except ValueError as exc:
            reader.problems.add(join(reader.path, "model"), str(exc))
            model = None
    nu = model.nu if model is not None else None
    nq = model.nq if model is not None else None
    nv = model.nv if model is not None else None

    command_mode = reader.string("command_mode", "torque", choices=COMMAND_MODES)
    # The limit is named after what it limits; a voltage limit has no safe default (it is the
    # supply of the motors the MJCF models), a torque limit keeps its historical 100 N·m.
    limit_key, other_key = ("voltage_limit", "torque_limit") if command_mode == "voltage" \
        else ("torque_limit", "voltage_limit")
    if reader.has(other_key):
        reader.raw(other_key)
        reader.problems.add(join(reader.path, other_key), f"only with command_mode = "
                            f"{'voltage' if other_key == 'voltage_limit' else 'torque'}; "
                            f"this plant takes {limit_key}")
    if limit_key == "voltage_limit" and not reader.has(limit_key):
        reader.raw(limit_key)  # records "required key is missing"
    torque_limit = read_vector(reader, limit_key, 100.0, nu)
    unit = "V" if command_mode == "voltage" else "N·m"
    if any(not 0.0 < v < MUJOCO_MAX_VALUE for v in torque_limit):
        reader.problems.add(
            join(reader.path, limit_key),
            f"every limit must be > 0 and < {MUJOCO_MAX_VALUE:g} {unit}, got {list(torque_limit)}",
        )
    initial_q = read_vector(reader, "initial_q", 0.0, nq)
    initial_dq = read_vector(reader, "initial_dq", 0.0, nv)
    ee_site = reader.string("ee_site", "ee")
    if model is not None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, ee_site) < 0:
        sites = [model.site(i).name for i in range(model.nsite)]
        reader.problems.add(
            join(reader.path, "ee_site"),
            f"no site {ee_site!r} in {path.name}; sites: {', '.join(sites) or '(none)'}",
        )
    on_bad_command = reader.string("on_bad_command", "zero", choices=BAD_COMMAND_POLICIES)
    substeps = reader.integer("substeps", 1, minimum=1)
    armature = None
    if reader.has("armature"):
        armature = read_vector(reader, "armature", 0.0, nv)
        if any(v < 0.0 for v in armature):
            reader.problems.add(join(reader.path, "armature"),
                                f"every entry must be >= 0 kg·m², got {list(armature)}")
    return MujocoParams(
        model_path=path,
        torque_limit=tuple(torque_limit),
        initial_q=initial_q,
        initial_dq=initial_dq,
        ee_site=ee_site,
        on_bad_command=on_bad_command,
        substeps=substeps,
        armature=armature,
        command_mode=command_mode,
    )


def read_vector(
    reader: TableReader, key: str, default: float, n: int | None
) -> tuple[float, ...]:
    """n numbers (or one, broadcast), ``default`` on every joint when the key is absent.

    ``n`` is None when the model could not be loaded: the key is then only marked as known,
    so that it is not reported as unknown on top of the model problem.
    """
    if n is None:
        reader.raw(key, None)
        return ()
    value = reader.vector(key, None, length=n)
    if value is None:
        return (default,) * n
    return tuple(value)


def ports(params: MujocoParams) -> PortTable:
    return PortTable(
        inputs=MujocoPlant.inputs,
        outputs=MujocoPlant.outputs,
        feedthrough=False,
        optional_inputs=frozenset({"wrench", "joint_torque"}),
    )


def build(params: MujocoParams, ctx: BuildContext) -> MujocoPlant:
    return MujocoPlant(
        params.model_path,
        ctx.dt,
        params.torque_limit,
        params.initial_q,
        params.initial_dq,
        ee_site=params.ee_site,
        on_bad_command=params.on_bad_command,
        substeps=params.substeps,
        armature=params.armature,
        command_mode=params.command_mode,
    )


KIND = Kind(
    name="mujoco",
    summary="MuJoCo plant: MJCF arm, torque (or MJCF-modelled voltage) motors and limits, "
    "wrench and joint-torque inputs",
    parse=parse,
    ports=ports,
    build=build,
)
