"""The run folder: its files, the lock that keeps two runs out of one, and reuse with --force."""

from __future__ import annotations

import fcntl
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from cosim.messages.errors import AuthorError
from cosim.messages.mcapfile import McapFormatError, count_checked_messages, read_statistics
from cosim.messages.recording import SPILL_NAME

LOCK_NAME = ".cosim.lock"
# Every figure a run can have, in the order they are drawn, and the formats `cosim plot`
# writes them in (plots.py draws them; the names live here because --force clears them).
FIGURES = ("tracking", "path", "deflection", "forces", "prediction", "motor")
FIGURE_FORMATS = ("png", "pdf", "svg")
# Every name a run writes at the top of its folder. --force removes these and nothing
# else, so a note or an analysis the researcher put beside a run is never lost to a
# mistyped --out, while nothing an earlier run wrote survives.
RUN_FILES = ("experiment.resolved.toml", "recording.mcap", "recording.mcap.part", SPILL_NAME,
             "summary.json",
             *(f"{name}.{fmt}" for name in FIGURES for fmt in FIGURE_FORMATS))
RUN_DIRS = ("logs", "access")  # access: a killed run's credentials (see access.py)
# Any one of these marks a folder as holding (part of) a run.
MARKERS = ("experiment.resolved.toml", "summary.json", "recording.mcap", SPILL_NAME)


class RunFolderError(AuthorError):
    """The run folder cannot be used: it holds a run, is in use, or is not a run folder."""


def os_reason(err: OSError) -> str:
    """One line for a failed file operation: what the OS said, and the path it said it of."""
    what = err.strerror or type(err).__name__
    path = f" ({err.filename})" if err.filename else ""
    return f"{what}{path}"


@dataclass
class RunFolder:
    path: Path
    _lock: IO[str] | None = field(default=None, repr=False, compare=False)

    @property
    def recording(self) -> Path:
        return self.path / "recording.mcap"

    @property
    def summary(self) -> Path:
        return self.path / "summary.json"

    @property
    def resolved(self) -> Path:
        return self.path / "experiment.resolved.toml"

    @property
    def plot(self) -> Path:
        return self.path / "tracking.png"

    @property
    def force_plot(self) -> Path:
        return self.path / "forces.png"

    def claim(self, force: bool = False) -> None:
        """Create and lock the folder for this run, or raise RunFolderError saying why not.

        The lock is an flock on ``.cosim.lock``: the OS drops it when this process ends,
        however it ends, so a killed run never leaves the folder locked.
        """
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"{self.path} is a file, not a run folder; choose another --out")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            lock = open(self.path / LOCK_NAME, "a+")  # noqa: SIM115 - held until release()
        except NotADirectoryError:
            raise RunFolderError(f"{self.path} cannot be a folder: a part of that path is a "
                                 "file; choose another --out") from None
        except OSError as err:
            raise RunFolderError(f"cannot create the run folder {self.path}: "
                                 f"{os_reason(err)}; choose another --out") from None
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "another process"
            lock.close()
            raise RunFolderError(f"{self.path} is in use by another run ({holder}); wait for "
                                 "it to end or choose another --out") from None
        try:
            self._clear_or_refuse(force)
            lock.seek(0)
            lock.truncate()
            lock.write(f"pid {os.getpid()}\n")
            lock.flush()
        except OSError as err:
            lock.close()
            raise RunFolderError(f"cannot prepare the run folder {self.path}: "
                                 f"{os_reason(err)}; choose another --out") from None
        except BaseException:
            lock.close()
            raise
        self._lock = lock

    def _clear_or_refuse(self, force: bool) -> None:
        present = {p.name for p in self.path.iterdir() if p.name != LOCK_NAME}
        if not present:
            return
        if not present & set(MARKERS):
            raise RunFolderError(
                f"{self.path} is not empty and does not look like a run folder (no "
                f"summary.json, experiment.resolved.toml or recording); nothing was deleted. "
                f"Choose another --out")
        if not force:
            raise RunFolderError(f"{self.path} already holds a run; use --force to replace it "
                                 "or choose another --out")
        for name in RUN_FILES:
            (self.path / name).unlink(missing_ok=True)
        for name in RUN_DIRS:
            shutil.rmtree(self.path / name, ignore_errors=True)

    def release(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def verify_recording(path: Path, expected: int) -> str:
    """Why the recording at ``path`` cannot be trusted ("" when it reads back complete).

    First its summary (the index at the end of an MCAP file): a torn or truncated file has
    none. Then every byte of the data section is checked against its CRCs (the section's
    and each chunk's) and the messages its indexes list are counted against what was
    written: a count that differs means messages went missing.
    """
    try:
        with open(path, "rb") as stream:
            statistics = read_statistics(stream)
            if statistics is None:
                return "recording.mcap cannot be read back: it has no summary (truncated?)"
            indexed = statistics.message_count
            stream.seek(0)
            read = count_checked_messages(stream)
    except (OSError, McapFormatError, EOFError) as err:
        return f"recording.mcap cannot be read back: {type(err).__name__}: {err}"
    if indexed != expected or read != expected:
        return (f"recording.mcap holds {read} readable messages ({indexed} in its index) but "
                f"{expected} were written")
    return ""
