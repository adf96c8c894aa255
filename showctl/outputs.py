"""Where commands write their files, so that no command destroys data (issue 20, item 4).

Every command that writes a file plans it with :func:`plan_output` before doing its work, then
writes it with :meth:`Output.write` (one whole file), :meth:`Output.publish_dir` (several files
into a folder) or, for a flight log, hands :attr:`Output.path` to the writer, which opens it with
:func:`open_log_file`.

Rules (Decision):

1. **Never an input.** An output that is the same file as any input of the command (same
   ``st_dev`` and ``st_ino`` once symlinks are followed, so hard links and symlinks count) is
   refused, ``--overwrite`` or not.
2. **Named outputs are not replaced silently.** An output the user named that already exists is
   refused unless ``--overwrite``. A default name (one the command made up, such as
   ``runs/<show>-lab-s0.mcap``) never replaces anything: the first free name ``NAME-1.ext``,
   ``NAME-2.ext``, … is taken, so a command can run twice.
3. **Whole files appear whole.** ``.showc``, ``.skyc``, HTML, CSV, JSON, PNG and YAML outputs are
   written to a temporary file in the target's directory, flushed to disk and moved into place in
   one step: ``os.link`` (fails if the name was taken meanwhile) or, with ``--overwrite``,
   ``os.replace``. The file gets the mode the umask gives (``0o666 & ~umask``), as ``open`` would.
   A failed write removes the temporary file and leaves any old file untouched.
4. **Logs are written in place.** A flight log's crash durability depends on being written where
   it will stay (a killed writer leaves a readable prefix), so it is created with ``O_EXCL`` at its
   final name; ``--overwrite`` first removes an old *regular* file. Only a regular file can be an
   output: a FIFO, a directory, a device or a socket is refused with a clear message (a FIFO used
   to crash the MCAP writer with ``OSError: Illegal seek``).

Everything here raises :class:`OutputError` (exit code 2, a message naming the paths and a hint).
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
import stat
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Literal

from showctl.errors import ShowctlError

__all__ = [
    "Output", "OutputError", "check_not_input", "free_name", "open_log_file", "plan_output", "same_file",
    "write_atomic",
]

OutputKind = Literal["file", "log", "dir"]
"""What an output is: one whole file, a flight log (written in place), or a folder of files."""

MAX_SUFFIX = 9999
"""Largest free-name suffix tried (``NAME-9999.ext``) before giving up."""

_HINT_OVERWRITE = "give another name, or add --overwrite to replace it"


class OutputError(ShowctlError, ValueError):
    """An output file cannot be written without destroying data, or cannot be written at all."""


# --- checks ------------------------------------------------------------------------------------
def _stat(path: Path) -> os.stat_result | None:
    """``os.stat`` (symlinks followed), None when the path or its target does not exist."""
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError:
        return None


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name the same existing file (same device and inode, symlinks followed)."""
    sa, sb = _stat(Path(a)), _stat(Path(b))
    return sa is not None and sb is not None and (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def check_not_input(out: str | Path, inputs: Iterable[str | Path | None]) -> None:
    """Refuse an output that is the same file as one of the inputs.

    Raises:
        OutputError: ``out`` and an input are one file (also through a symlink or a hard link).
    """
    out = Path(out)
    so = _stat(out)
    if so is None:
        return
    for inp in inputs:
        if inp is None:
            continue
        si = _stat(Path(inp))
        if si is not None and (si.st_dev, si.st_ino) == (so.st_dev, so.st_ino):
            how = "" if Path(inp) == out else " (through a link)"
            raise OutputError(f"the output {out} is the same file as the input {inp}{how}: writing it would destroy "
                              "the input",
                              hint="write the output to another file name")


def _kind_of(mode: int) -> str | None:
    """What a non-regular file is, in words; None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _check_regular(path: Path, what: str) -> bool:
    """True when ``path`` exists (as a regular file); False when it does not exist.

    Raises:
        OutputError: it exists and is not a regular file (directory, FIFO, device, socket).
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.lexists(path):  # a dangling symlink: a name that is taken
            raise OutputError(f"{what} {path} is a symbolic link to a missing file",
                              hint="remove the link or give another name") from None
        return False
    except NotADirectoryError:
        raise OutputError(f"{what} {path}: a part of the path is not a directory",
                          hint="give a path inside an existing directory") from None
    except OSError as exc:
        raise OutputError(f"cannot check {what} {path}: {exc.strerror or exc}") from None
    kind = _kind_of(st.st_mode)
    if kind is not None:
        raise OutputError(f"{what} {path} is {kind}, not a regular file",
                          hint="give the name of a regular file (a new one, or an old one with --overwrite)")
    return True


def free_name(path: str | Path, taken: Callable[[Path], bool] | None = None) -> Path:
    """``path`` if it is free, else the first free ``stem-1.ext``, ``stem-2.ext``, …

    Args:
        path: the default name.
        taken: whether a candidate is taken (default: it exists, dangling symlinks included).
    Raises:
        OutputError: no free name up to ``MAX_SUFFIX``.
    """
    path = Path(path)
    taken = taken or (lambda p: os.path.lexists(p))
    if not taken(path):
        return path
    for k in range(1, MAX_SUFFIX + 1):
        cand = path.with_name(f"{path.stem}-{k}{path.suffix}")
        if not taken(cand):
            return cand
    raise OutputError(f"no free name next to {path} (tried up to -{MAX_SUFFIX})",
                      hint="clean up the directory or give the output a name")


# --- writing -----------------------------------------------------------------------------------
Payload = bytes | str | Callable[[BinaryIO], None]
"""What :func:`write_atomic` writes: bytes, text (UTF-8), or a function writing to a binary file."""


def _temp_file(directory: Path, name: str) -> tuple[Path, int]:
    """A new temporary file ``.NAME.XXXXXXXX.tmp`` in ``directory``, mode ``0o666 & ~umask``."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
    for _ in range(100):
        tmp = directory / f".{name}.{secrets.token_hex(4)}.tmp"
        try:
            return tmp, os.open(tmp, flags, 0o666)
        except FileExistsError:
            continue
    raise OutputError(f"cannot create a temporary file in {directory}")  # pragma: no cover


def _fill(fd: int, data: Payload) -> None:
    with os.fdopen(fd, "wb") as f:
        if isinstance(data, str):
            f.write(data.encode("utf-8"))
        elif isinstance(data, (bytes, bytearray, memoryview)):
            f.write(data)
        else:
            data(f)
        f.flush()
        os.fsync(f.fileno())


def _os_error(path: Path, exc: OSError) -> OutputError:
    return OutputError(f"cannot write {path}: {exc.strerror or exc}",
                       hint="check that the directory exists, is writable and has free space")


def write_atomic(path: str | Path, data: Payload, *, replace: bool = False) -> Path:
    """Write one whole file: to a temporary file beside it, then moved into place in one step.

    Args:
        path: the file to write; its directory must exist.
        data: bytes, text (written as UTF-8) or a function that writes to the open binary file.
        replace: replace an existing file (``os.replace``); otherwise an existing name is refused
            (the file is linked into place with ``os.link``, which never replaces).
    Returns:
        ``path``.
    Raises:
        OutputError: the name exists (``replace=False``), is not a regular file, or writing
            failed (the temporary file is removed and an old file is left as it was).
    """
    path = Path(path)
    if _check_regular(path, "the output") and not replace:
        raise OutputError(f"the output {path} already exists", hint=_HINT_OVERWRITE)
    directory = path.parent if str(path.parent) else Path(".")
    try:
        tmp, fd = _temp_file(directory, path.name)
    except OSError as exc:
        raise _os_error(path, exc) from None
    try:
        _fill(fd, data)
        if replace:
            os.replace(tmp, path)
        else:
            _link_into_place(tmp, path)
    except FileExistsError:
        raise OutputError(f"the output {path} already exists", hint=_HINT_OVERWRITE) from None
    except OSError as exc:
        raise _os_error(path, exc) from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)  # after os.link, or on failure; after os.replace it is gone already
    return path


def _link_into_place(tmp: Path, path: Path) -> None:
    """Give ``tmp`` the name ``path`` without ever replacing a file there.

    ``os.link`` is atomic and fails with EEXIST; where the file system has no hard links (some
    FUSE and network mounts) the name is checked and the file renamed, which leaves a small race.
    """
    try:
        os.link(tmp, path, follow_symlinks=False)
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK, errno.EXDEV):
            raise
        if os.path.lexists(path):
            raise FileExistsError(errno.EEXIST, "File exists", str(path)) from None
        os.rename(tmp, path)


def open_log_file(path: str | Path, *, overwrite: bool = False) -> BinaryIO:
    """Create a flight log for writing in place: exclusively (``O_EXCL``) at its final name.

    Args:
        path: the log file; its directory must exist.
        overwrite: remove an existing regular file first (never a FIFO, directory or device).
    Returns:
        The open binary file (buffered, seekable), mode ``0o666 & ~umask``.
    Raises:
        OutputError: the name exists (without ``overwrite``), is not a regular file, or cannot be
            created.
    """
    path = Path(path)
    if _check_regular(path, "the flight log"):
        if not overwrite:
            raise OutputError(f"the flight log {path} already exists", hint=_HINT_OVERWRITE)
        try:
            os.unlink(path)
        except OSError as exc:
            raise OutputError(f"cannot replace the flight log {path}: {exc.strerror or exc}") from None
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except FileExistsError:
        raise OutputError(f"the flight log {path} already exists (created meanwhile)", hint=_HINT_OVERWRITE) from None
    except OSError as exc:
        raise OutputError(f"cannot create the flight log {path}: {exc.strerror or exc}",
                          hint="check that the directory exists and is writable") from None
    return os.fdopen(fd, "wb")


# --- planning ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Output:
    """One planned output of a command: where it goes and by which rules it is written.

    Attributes:
        path: where it will be written (a default name already moved to a free one).
        kind: ``"file"`` (one whole file), ``"log"`` (a flight log, written in place) or ``"dir"``
            (a folder the command writes several files into).
        explicit: the user named it (an existing one is refused without ``overwrite``); False for
            a default name (never replaces; the next free name is taken instead).
        overwrite: ``--overwrite`` was given.
        inputs: the command's input files (an output may never be one of them).
    """

    path: Path
    kind: OutputKind = "file"
    explicit: bool = True
    overwrite: bool = False
    inputs: tuple[Path, ...] = ()

    def write(self, data: Payload) -> Path:
        """Write this whole-file output atomically (see :func:`write_atomic`); the path written.

        A default name taken since planning moves on to the next free name.
        """
        check_not_input(self.path, self.inputs)
        if self.explicit:
            return write_atomic(self.path, data, replace=self.overwrite)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(MAX_SUFFIX):
            cand = free_name(self.path)
            try:
                return write_atomic(cand, data, replace=False)
            except OutputError:
                if not os.path.lexists(cand):
                    raise
        raise OutputError(f"no free name next to {self.path}")  # pragma: no cover

    def prepare_log(self) -> Path:
        """Make way for a flight log the writer will create with ``O_EXCL`` at :attr:`path`.

        With ``overwrite`` an existing regular file there is removed now (never an input; a
        FIFO, directory or device is refused); otherwise nothing is touched and the writer
        refuses an existing name. Returns the path to give the writer.
        """
        check_not_input(self.path, self.inputs)
        if _check_regular(self.path, "the flight log"):
            if not (self.explicit and self.overwrite):
                raise OutputError(f"the flight log {self.path} already exists", hint=_HINT_OVERWRITE)
            try:
                os.unlink(self.path)
            except OSError as exc:
                raise OutputError(f"cannot replace the flight log {self.path}: {exc.strerror or exc}") from None
        return self.path

    @contextlib.contextmanager
    def staging(self) -> Iterator[Path]:
        """A temporary folder beside the target (same file system) to write files into before
        :meth:`publish_dir` moves them into place; removed on exit, whatever happened."""
        parent = self.path.parent if str(self.path.parent) else Path(".")
        try:
            parent.mkdir(parents=True, exist_ok=True)
            tmp = parent / f".{self.path.name}.{secrets.token_hex(4)}.tmp"
            tmp.mkdir()
        except OSError as exc:
            raise _os_error(self.path, exc) from None
        try:
            yield tmp
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def publish_dir(self, files: Iterable[Path]) -> list[Path]:
        """Move finished files (each in a :meth:`staging` folder) into this folder output.

        All target names are checked before any is moved: a named folder holding one of them is
        refused without ``overwrite``; a default folder moves on to ``NAME-1``, ``NAME-2``, …
        Returns the paths written, in the order given.
        """
        files = list(files)
        names = [f.name for f in files]

        def blocked(folder: Path) -> bool:
            if os.path.lexists(folder) and not folder.is_dir():
                return True
            return any(os.path.lexists(folder / n) for n in names)

        folder = self.path
        if not self.explicit:
            folder = free_name(self.path, taken=blocked)
        elif os.path.lexists(folder) and not folder.is_dir():
            raise OutputError(f"the output folder {folder} exists and is not a folder",
                              hint="give the name of a folder (new or existing)")
        elif not self.overwrite:
            clash = [n for n in names if os.path.lexists(folder / n)]
            if clash:
                raise OutputError(f"the output folder {folder} already holds {clash[0]}"
                                  + (f" and {len(clash) - 1} more of the files to write" if len(clash) > 1 else ""),
                                  hint="give another folder, or add --overwrite to replace them")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _os_error(folder, exc) from None
        out: list[Path] = []
        for f in files:
            target = folder / f.name
            check_not_input(target, self.inputs)
            _check_regular(target, "the output")
            try:
                if self.overwrite:
                    os.replace(f, target)
                else:
                    _link_into_place(f, target)
            except FileExistsError:
                raise OutputError(f"the output {target} already exists", hint=_HINT_OVERWRITE) from None
            except OSError as exc:
                raise _os_error(target, exc) from None
            out.append(target)
        return out


def plan_output(given: str | Path | None, default: str | Path | None = None, *,
                inputs: Iterable[str | Path | None] = (), overwrite: bool = False,
                kind: OutputKind = "file", make_parents: bool | None = None) -> Output:
    """Check an output before the command does its work, and say where it will go.

    Args:
        given: the path the user named (None: use ``default``).
        default: the command's own name for it; taken only if free, else ``NAME-1``, …
        inputs: every input file of the command (None entries are skipped).
        overwrite: ``--overwrite``: a named existing file may be replaced (never an input).
        kind: ``"file"``, ``"log"`` or ``"dir"`` (see :class:`Output`).
        make_parents: create missing parent folders (default: only for default names).
    Raises:
        OutputError: the output is an input, exists without ``overwrite``, is not a regular
            file (a FIFO, directory or device; for ``"dir"``: not a folder), or its folder is
            missing.
    """
    if given is None and default is None:
        raise OutputError("no output path given")  # a programming error of the command
    explicit = given is not None
    path = Path(given if given is not None else default)  # type: ignore[arg-type]
    ins = tuple(Path(p) for p in inputs if p is not None)
    if make_parents is None:
        make_parents = not explicit
    if kind == "dir":
        check_not_input(path, ins)
        if os.path.lexists(path) and not path.is_dir():
            if explicit:
                raise OutputError(f"the output folder {path} exists and is not a folder",
                                  hint="give the name of a folder (new or existing)")
            path = free_name(path, taken=lambda p: os.path.lexists(p) and not p.is_dir())
        return Output(path, kind, explicit, overwrite, ins)
    what = "the flight log" if kind == "log" else "the output"
    if explicit:
        check_not_input(path, ins)
        if _check_regular(path, what) and not overwrite:
            raise OutputError(f"{what} {path} already exists", hint=_HINT_OVERWRITE)
    else:
        path = free_name(path)  # a default name never replaces anything, an input least of all
    parent = path.parent if str(path.parent) else Path(".")
    if make_parents:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the folder {parent} for {path}: {exc.strerror or exc}") from None
    elif not parent.is_dir():
        raise OutputError(f"the folder of {what} {path} does not exist", hint=f"create {parent} first")
    return Output(path, kind, explicit, overwrite, ins)
