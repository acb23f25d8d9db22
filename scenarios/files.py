"""Reading files a scenario names, as untrusted input: bounded, regular files only, inside its folder.

A scenario file may be shared between groups and run on CI machines, so a path in it is not
trusted: a packing file is named relative to the scenario's folder, without ``..``, and must
resolve (symbolic links followed) to a regular file inside that folder, no larger than a cap.
Whatever is wrong with a path that leaves the folder, the message is the same, so an error never
tells whether a file exists outside it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path, PurePosixPath

from .show import shown

#: largest scenario file read (a scene of 10^5 explicit particles is ~15 MB of TOML)
MAX_SCENARIO_BYTES = 16 * 2**20
#: largest packing file read (10^5 particles are ~30 MB of JSON)
MAX_PACKING_BYTES = 64 * 2**20
#: longest path a scenario may give
MAX_PATH = 255


def read_bounded(path: Path, limit: int, what: str) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes; ``ValueError`` saying what is wrong.

    FIFOs, devices and folders are refused before they are read (a FIFO would block, ``/dev/zero``
    never end); the file is opened non-blocking and read to at most ``limit + 1`` bytes.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ValueError(f"no such file {shown(str(path), 120)}") from None
    except OSError as exc:
        raise ValueError(f"cannot open {shown(str(path), 120)}: {exc.strerror or type(exc).__name__}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ValueError(f"{shown(str(path), 120)} is a folder, not a {what}")
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{shown(str(path), 120)} is not a regular file (a FIFO, socket or device)")
        if st.st_size > limit:
            raise ValueError(f"{shown(str(path), 120)} is {st.st_size} bytes; a {what} is at most {limit}")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            raw = fh.read(limit + 1)
    except OSError as exc:
        raise ValueError(f"cannot read {shown(str(path), 120)}: {exc.strerror or type(exc).__name__}") from None
    finally:
        os.close(fd)
    if len(raw) > limit:
        raise ValueError(f"{shown(str(path), 120)} is larger than {limit} bytes (a {what} is at most that)")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{shown(str(path), 120)} is not UTF-8 text (byte {exc.start})") from None


def inside(base_dir: str | os.PathLike | None, name: object, field: str) -> Path:
    """The file ``name`` (relative, no ``..``) resolved inside ``base_dir`` (default: the working folder).

    Raises
    ------
    ValueError
        Naming ``field`` and what is allowed; the same message for every path that would leave
        the folder (absolute, ``..``, a symbolic link pointing out), existing or not.
    """
    if not isinstance(name, str) or not name or len(name) > MAX_PATH or "\x00" in name:
        raise ValueError(f"{field} = {shown(name)}: a file name relative to the scenario's folder, "
                         f"1 to {MAX_PATH} characters")
    outside = ValueError(f"{field} = {shown(name)}: must name a file inside the scenario's folder (a relative "
                         "path without '..'; absolute paths and links leading out of the folder are refused)")
    parts = PurePosixPath(name).parts
    if PurePosixPath(name).is_absolute() or ".." in parts or "\\" in name:
        raise outside
    base = Path(os.path.realpath(base_dir if base_dir is not None else os.getcwd()))
    target = Path(os.path.realpath(base / name))
    if target != base and base not in target.parents:
        raise outside
    return target
