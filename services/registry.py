"""Participant kinds by name: how each reads its parameters, declares its ports and is built."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.runtime.params import TableReader
from services.runtime.participant import Participant, PortSpec


@dataclass(frozen=True, slots=True)
class BuildContext:
    """What a kind needs to know about the run when it builds its participant."""

    name: str
    dt: float
    steps: int
    seed: int
    base_dir: Path


@dataclass(frozen=True, slots=True)
class PortTable:
    """The declared interface of a configured participant, known before anything is built."""

    inputs: Mapping[str, PortSpec]
    outputs: Mapping[str, PortSpec]
    feedthrough: bool
    optional_inputs: frozenset[str] = frozenset()


@dataclass(frozen=True, slots=True)
class Kind:
    """A participant kind: ``parse`` reads its own keys from the participant's table (the
    common keys kind/period/fault are already read), ``ports`` declares the interface for the
    given parameters and ``build`` makes the participant object."""

    name: str
    summary: str
    parse: Callable[[TableReader, BuildContext], Any]
    ports: Callable[[Any], PortTable]
    build: Callable[[Any, BuildContext], Participant]


# Imported lazily so that `cosim --help` or a config error does not pay for MuJoCo/pinocchio.
_KIND_MODULES: dict[str, str] = {
    "mujoco": "services.plant_mujoco.kind",
    "controller": "services.controllers.kind",
    "human": "services.human.kind",
    "gp": "services.gp.kind",
    "fmu": "services.fmu.kind",
    "variant": "services.variant.kind",
}


def kind_names() -> list[str]:
    return sorted(_KIND_MODULES)


def get_kind(name: str) -> Kind:
    """The Kind registered under ``name``; KeyError for an unknown kind."""
    module = importlib.import_module(_KIND_MODULES[name])
    return module.KIND
