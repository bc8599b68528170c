"""Builds the DC-motor FMU from its C sources with the system compiler and fmpy's FMI headers.

The result is cached: ``build_fmu`` returns the existing ``dc_motor.fmu`` when the hash of
the sources, the model description, the compiler command and the platform is unchanged,
and otherwise compiles into a temporary folder and moves the finished archive into place
atomically, so concurrent builds (several participant processes) never see half a file.
"""

from __future__ import annotations

import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

log = logging.getLogger(__name__)

# The C sources live in the top-level plant_fmu/ folder of the source tree.
PLANT_FMU_DIR = Path(__file__).resolve().parents[2] / "plant_fmu"
MODEL_DIR = PLANT_FMU_DIR / "dc_motor"
SOURCES = ("motor.h", "motor.c", "fmi2_cs.c")
MODEL_IDENTIFIER = "dc_motor"
DEFAULT_OUT_DIR = PLANT_FMU_DIR / "build"
BUILTIN_NAME = "builtin:dc_motor"
_CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror")


class FmuBuildError(RuntimeError):
    """The FMU could not be built (no compiler, compiler error, unsupported platform)."""


def fmi_headers_dir() -> Path:
    """The folder of FMI headers fmpy ships (fmi2Functions.h and friends)."""
    import fmpy

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise FmuBuildError(f"fmpy {fmpy.__version__} ships no FMI headers under {path}")
    return path


def _platform_dir() -> tuple[str, str]:
    """FMI 2.0 binaries folder and shared-library suffix for this machine."""
    system, machine = platform.system(), platform.machine().lower()
    bits = "64" if machine in ("x86_64", "amd64", "aarch64", "arm64") else "32"
    if system == "Linux":
        return f"linux{bits}", ".so"
    if system == "Darwin":
        return f"darwin{bits}", ".dylib"
    raise FmuBuildError(f"building the FMU is supported on Linux and macOS, not {system}")


def _compiler() -> str:
    cc = os.environ.get("CC", "cc")
    found = shutil.which(cc) or shutil.which("gcc")
    if found is None:
        raise FmuBuildError(f"no C compiler found (tried $CC={cc!r} and gcc); install gcc")
    return found


def source_hash(compiler: str) -> str:
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (MODEL_DIR / "sources" / name).read_bytes())
    digest.update((MODEL_DIR / "modelDescription.xml").read_bytes())
    digest.update(" ".join((compiler, *_CFLAGS, *_platform_dir())).encode())
    return digest.hexdigest()


def build_fmu(out_dir: Path | str | None = None, *, force: bool = False) -> Path:
    """Build (or reuse) ``dc_motor.fmu`` in ``out_dir`` (default plant_fmu/build) and return it."""
    if not (MODEL_DIR / "modelDescription.xml").is_file():
        raise FmuBuildError(f"the DC-motor FMU sources are not at {MODEL_DIR} (a source tree "
                            "is needed to build it)")
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT_DIR
    out.mkdir(parents=True, exist_ok=True)
    compiler = _compiler()
    digest = source_hash(compiler)
    target = out / f"{MODEL_IDENTIFIER}.fmu"
    stamp = out / f"{MODEL_IDENTIFIER}.fmu.sha256"
    if not force and target.is_file() and stamp.is_file() and stamp.read_text().strip() == digest:
        return target
    binaries, suffix = _platform_dir()
    with tempfile.TemporaryDirectory(prefix="cosim-fmu-", dir=out) as tmp:
        library = Path(tmp) / f"{MODEL_IDENTIFIER}{suffix}"
        command = [compiler, *_CFLAGS, "-I", str(fmi_headers_dir()), "-o", str(library),
                   *(str(MODEL_DIR / "sources" / n) for n in SOURCES if n.endswith(".c")), "-lm"]
        log.info("building %s: %s", target, " ".join(command))
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise FmuBuildError(
                f"compiling the DC-motor FMU failed ({' '.join(command)}):\n{result.stderr}"
            )
        archive = Path(tmp) / "dc_motor.fmu"
        with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(MODEL_DIR / "modelDescription.xml", "modelDescription.xml")
            zf.write(library, f"binaries/{binaries}/{library.name}")
            for name in SOURCES:
                zf.write(MODEL_DIR / "sources" / name, f"sources/{name}")
        os.replace(archive, target)
        stamp_tmp = Path(tmp) / "stamp"
        stamp_tmp.write_text(digest + "\n")
        os.replace(stamp_tmp, stamp)
    return target
