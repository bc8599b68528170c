"""One FMU instance behind fmpy: every FMI call's status checked in one place, logs to logging.

``FmuModel`` is an FMU file read once: its model description, its variables by name and
the folder it was extracted to (one extraction per file content per process). ``FmuInstance``
is one instantiated slave (FMI 2.0 or 3.0 Co-Simulation); value references are resolved
by the caller once (``FmuModel.variable``) and the instance then only moves numbers.
Instances are pooled (``acquire``/``release``): a released instance is reset with the FMI
reset function and handed out again, so a sweep of runs in one process loads the shared
library and instantiates once.
"""

from __future__ import annotations

import atexit
import ctypes
import difflib
import hashlib
import logging
import shutil
import tempfile
import threading
import zipfile
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fmpy
import fmpy.fmi2
import fmpy.fmi3
from fmpy.fmi1 import FMICallException
from fmpy.model_description import ModelDescription, ModelVariable

log = logging.getLogger("cosim.fmu")

# FMI status codes, the same numbers in FMI 2.0 and 3.0.
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_LOG_LEVEL = (logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
              logging.INFO)
_LOG_LINES_KEPT = 64
REAL_TYPES = ("Real", "Float64", "Float32")
INTEGER_TYPES = ("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                 "Int64", "UInt64")


class FmuError(RuntimeError):
    """An FMU file cannot be used (missing, corrupt, wrong FMI kind or version)."""


class FmuCallError(RuntimeError):
    """An FMI function returned error or fatal; carries the FMU's own log lines."""

    def __init__(self, instance: str, function: str, status: int, log_lines: Sequence[str]):
        self.instance = instance
        self.function = function
        self.status = status
        self.log_lines = tuple(log_lines)
        label = _STATUS[status] if 0 <= status < len(_STATUS) else f"status {status}"
        tail = "".join(f"\n  FMU log: {line}" for line in self.log_lines)
        tail = tail or "\n  (the FMU logged nothing)"
        super().__init__(f"FMU instance {instance!r}: {function} returned {label}{tail}")


@dataclass(frozen=True, slots=True)
class Variable:
    """A resolved FMU variable: its name, value reference, base type and causality."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    initial: str | None
    start: Any


def _extract_root() -> Path:
    root = Path(tempfile.mkdtemp(prefix="cosim-fmu-x-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    return root


_extract_lock = threading.Lock()
_extract_dir: Path | None = None
_models: dict[str, FmuModel] = {}


class FmuModel:
    """An FMU file, checked and extracted once per content hash (see ``load_model``)."""

    def __init__(self, path: Path, description: ModelDescription, unzip_dir: Path) -> None:
        self.path = path
        self.description = description
        self.unzip_dir = unzip_dir
        self.version = description.fmiVersion
        self.identifier = description.coSimulation.modelIdentifier
        self.variables = {
            v.name: _variable(v) for v in description.modelVariables
        }
        self._pool: list[FmuInstance] = []
        self._pool_lock = threading.Lock()

    def variable(self, name: str) -> Variable:
        """The variable called ``name``; KeyError with the closest names otherwise."""
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(unknown_variable_message(name, self.variables)) from None

    def acquire(self, name: str) -> FmuInstance:
        """A fresh-state instance: a pooled one after FMI reset, or a new one."""
        with self._pool_lock:
            instance = self._pool.pop() if self._pool else None
        if instance is None:
            return FmuInstance(self, name)
        instance.reset(name)
        return instance

    def release(self, instance: FmuInstance) -> None:
        """Give a finished instance back for reuse (it is reset when acquired again)."""
        instance.terminate()
        with self._pool_lock:
            self._pool.append(instance)


def unknown_variable_message(name: str, variables: Sequence[str] | dict) -> str:
    names = list(variables)
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    hint = f"; closest: {', '.join(close)}" if close else ""
    return f"the FMU has no variable {name!r}{hint}"


def _variable(v: ModelVariable) -> Variable:
    return Variable(v.name, int(v.valueReference), v.type, v.causality, v.variability,
                    v.initial, v.start)


def load_model(path: Path) -> FmuModel:
    """Read and extract an FMU (cached by content); FmuError says what is wrong with it."""
    global _extract_dir
    if not path.is_file():
        raise FmuError(f"no FMU file {str(path)!r}")
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    with _extract_lock:
        if digest in _models:
            return _models[digest]
        try:
            with zipfile.ZipFile(path) as zf:
                if "modelDescription.xml" not in zf.namelist():
                    raise FmuError(f"{path} is a zip archive without modelDescription.xml: "
                                   "not an FMU")
        except zipfile.BadZipFile:
            raise FmuError(f"{path} is not an FMU (not a zip archive; corrupt or truncated?)") \
                from None
        try:
            description = fmpy.read_model_description(str(path), validate=True)
        except Exception as exc:  # fmpy raises plain Exceptions and lxml errors on bad XML
            raise FmuError(f"{path}: invalid modelDescription.xml: {exc}") from None
        if description.fmiVersion not in ("2.0", "3.0"):
            raise FmuError(f"{path} is an FMI {description.fmiVersion} FMU; FMI 2.0 and 3.0 "
                           "Co-Simulation FMUs are supported")
        if description.coSimulation is None:
            raise FmuError(f"{path} is a Model Exchange-only FMU; this participant runs "
                           "Co-Simulation FMUs (export it with Co-Simulation, or wrap it)")
        if _extract_dir is None:
            _extract_dir = _extract_root()
        unzip_dir = _extract_dir / digest[:16]
        if not unzip_dir.is_dir():
            fmpy.extract(str(path), str(unzip_dir))
        binary = _binary_path(unzip_dir, description)
        if not binary.is_file():
            raise FmuError(f"{path} has no binary for this platform ({fmpy.platform}); "
                           f"it holds: {', '.join(sorted(fmpy.supported_platforms(str(path))))}")
        model = FmuModel(path, description, unzip_dir)
        _models[digest] = model
        return model


def _binary_path(unzip_dir: Path, description: ModelDescription) -> Path:
    identifier = description.coSimulation.modelIdentifier
    platform = fmpy.platform_tuple if description.fmiVersion == "3.0" else fmpy.platform
    return unzip_dir / "binaries" / platform / f"{identifier}{fmpy.sharedLibraryExtension}"


class FmuInstance:
    """One Co-Simulation slave; ``check`` is the single place every FMI status goes through."""

    def __init__(self, model: FmuModel, name: str) -> None:
        self.model = model
        self.name = name
        self.log_lines: deque[str] = deque(maxlen=_LOG_LINES_KEPT)
        self._logger = logging.getLogger(f"cosim.fmu.{name}")
        self.v3 = model.version == "3.0"
        cls = fmpy.fmi3.FMU3Slave if self.v3 else fmpy.fmi2.FMU2Slave
        self._fmu = self.check("load shared library", lambda: cls(
            guid=model.description.guid,
            unzipDirectory=str(model.unzip_dir),
            modelIdentifier=model.identifier,
            instanceName=name,
        ))
        self._instantiate()

    # -- the one place FMI statuses are checked ------------------------------------------

    def check(self, function: str, call: Callable[[], Any]) -> Any:
        """Run one FMI call: error/fatal (or a failed instantiate) raises FmuCallError."""
        try:
            result = call()
        except FMICallException as exc:
            raise FmuCallError(self.name, exc.function, exc.status, self.log_lines) from None
        except FmuCallError:
            raise
        except Exception as exc:  # fmpy reports a failed load/instantiate as a plain Exception
            lines = [*self.log_lines, f"({exc})"]
            raise FmuCallError(self.name, function, 3, lines) from None
        if isinstance(result, int) and result in (1, 2):
            # warning or discard: the step went through; say so without failing the run
            self._logger.warning("%s returned %s", function, _STATUS[result])
        return result

    def _on_log(self, status: int, category: bytes | None, message: bytes | None) -> None:
        text = (message or b"").decode("utf-8", "replace")
        cat = (category or b"").decode("utf-8", "replace")
        self.log_lines.append(f"[{_STATUS[status] if 0 <= status < 6 else status}] {cat}: {text}")
        level = _LOG_LEVEL[status] if 0 <= status < 6 else logging.ERROR
        self._logger.log(level, "%s: %s", cat, text)

    def _instantiate(self) -> None:
        fmu = self._fmu
        if self.v3:
            def log3(env, status, category, message):
                self._on_log(status, category, message)

            self.check("fmi3InstantiateCoSimulation",
                       lambda: fmu.instantiate(loggingOn=False, logMessage=log3))
        else:
            callbacks = fmpy.fmi2.fmi2CallbackFunctions()

            def log2(env, instance, status, category, message):
                self._on_log(status, category, message)

            callbacks.logger = fmpy.fmi2.fmi2CallbackLoggerTYPE(log2)
            callbacks.allocateMemory = fmpy.fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            callbacks.freeMemory = fmpy.fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
            # fmpy's native proxy formats the printf-style arguments ctypes cannot pass on
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(callbacks))
            self._callbacks = callbacks  # the C side keeps pointers into it
            self.check("fmi2Instantiate", lambda: fmu.instantiate(callbacks=callbacks))
        self._vr_buffers: dict[tuple[int, ...], Any] = {}

    def reset(self, name: str) -> None:
        self.log_lines.clear()
        self.check("reset", self._fmu.reset)
        self.name = name
        self._logger = logging.getLogger(f"cosim.fmu.{name}")

    # -- initialisation ------------------------------------------------------------------

    def initialize(self, values: Sequence[tuple[Variable, Any]], start_time: float) -> None:
        """Set parameters and start values, then enter and leave initialisation mode."""
        fmu = self._fmu
        if not self.v3:
            self.check("fmi2SetupExperiment", lambda: fmu.setupExperiment(startTime=start_time))
            for variable, value in values:
                self.set_value(variable, value)
            self.check("fmi2EnterInitializationMode", fmu.enterInitializationMode)
            self.check("fmi2ExitInitializationMode", fmu.exitInitializationMode)
        else:
            for variable, value in values:
                self.set_value(variable, value)
            self.check("fmi3EnterInitializationMode",
                       lambda: fmu.enterInitializationMode(startTime=start_time))
            self.check("fmi3ExitInitializationMode", fmu.exitInitializationMode)

    def set_value(self, variable: Variable, value: Any) -> None:
        fmu, vr = self._fmu, [variable.vr]
        kind = variable.type
        if kind in REAL_TYPES:
            setter = (fmu.setFloat32 if kind == "Float32" else fmu.setFloat64) if self.v3 \
                else fmu.setReal
            self.check(f"set {variable.name}", lambda: setter(vr, [float(value)]))
        elif kind == "Boolean":
            self.check(f"set {variable.name}", lambda: fmu.setBoolean(vr, [bool(value)]))
        elif kind == "String":
            self.check(f"set {variable.name}", lambda: fmu.setString(vr, [str(value)]))
        elif kind in INTEGER_TYPES:
            if not self.v3:
                setter = fmu.setInteger
            else:  # FMI 3.0 enumerations are Int64
                setter = getattr(fmu, "setInt64" if kind == "Enumeration" else f"set{kind}")
            self.check(f"set {variable.name}", lambda: setter(vr, [int(value)]))
        else:
            raise FmuError(f"cannot set {variable.name}: type {kind} is not supported")

    # -- the step loop: reals only, value references resolved once ------------------------

    def real_io(self, vrs: Sequence[int]) -> RealIO:
        """Pre-built ctypes buffers for moving a fixed set of reals in and out."""
        return RealIO(self, tuple(vrs))

    def do_step(self, t: float, h: float) -> None:
        fmu = self._fmu
        if self.v3:
            result = self.check("fmi3DoStep", lambda: fmu.doStep(t, h))
            if result[1]:
                raise FmuCallError(self.name, "fmi3DoStep", 3,
                                   [*self.log_lines, "(the FMU asked to terminate)"])
        else:
            self.check("fmi2DoStep", lambda: fmu.fmi2DoStep(fmu.component, t, h, 1))

    def terminate(self) -> None:
        self.check("terminate", self._fmu.terminate)

    def free(self) -> None:
        self._fmu.freeInstance()


class RealIO:
    """Set or get one fixed list of real variables without building ctypes arrays per call."""

    def __init__(self, instance: FmuInstance, vrs: tuple[int, ...]) -> None:
        self.instance = instance
        self.n = len(vrs)
        fmu = instance._fmu
        if instance.v3:
            from fmpy.fmi3 import fmi3Float64, fmi3ValueReference

            self._vr = (fmi3ValueReference * self.n)(*vrs)
            self.values = (fmi3Float64 * self.n)()
            self._set = fmu.fmi3SetFloat64
            self._get = fmu.fmi3GetFloat64
            self._extra = (self.n,)
            self._names = ("fmi3SetFloat64", "fmi3GetFloat64")
        else:
            from fmpy.fmi2 import fmi2Real, fmi2ValueReference

            self._vr = (fmi2ValueReference * self.n)(*vrs)
            self.values = (fmi2Real * self.n)()
            self._set = fmu.fmi2SetReal
            self._get = fmu.fmi2GetReal
            self._extra = ()
            self._names = ("fmi2SetReal", "fmi2GetReal")
        self._fmu = fmu

    def set(self, values: Sequence[float]) -> None:
        self.values[:] = values
        self.instance.check(self._names[0], lambda: self._set(
            self._fmu.component, self._vr, self.n, self.values, *self._extra))

    def get(self) -> list[float]:
        self.instance.check(self._names[1], lambda: self._get(
            self._fmu.component, self._vr, self.n, self.values, *self._extra))
        return self.values[:]
