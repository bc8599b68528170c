"""Distributed GP forward models (EIMC sec. 3.2-3.3): experts, fusion, online evolving."""

from services.gp.distributed import DistributedGP, MultiOutputGP, partition
from services.gp.evolving import EvolveSettings, EvolvingGP, UpdateInfo
from services.gp.exact import ExactGP, FitResult, fit_hyper, lml_and_grad
from services.gp.forward import ForwardModel, Scaler, recording_pairs, transition_pairs
from services.gp.fusion import METHODS, entropy_beta, fuse
from services.gp.kernel import Hyper, HyperBounds, ard_se
from services.gp.store import ModelFileError, dumps, load_model, loads, save_model

__all__ = [
    "METHODS",
    "DistributedGP",
    "EvolveSettings",
    "EvolvingGP",
    "ExactGP",
    "FitResult",
    "ForwardModel",
    "Hyper",
    "HyperBounds",
    "ModelFileError",
    "MultiOutputGP",
    "Scaler",
    "UpdateInfo",
    "ard_se",
    "dumps",
    "entropy_beta",
    "fit_hyper",
    "fuse",
    "lml_and_grad",
    "load_model",
    "loads",
    "partition",
    "recording_pairs",
    "save_model",
    "transition_pairs",
]
