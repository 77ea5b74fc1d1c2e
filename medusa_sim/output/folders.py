"""One writer per output folder, a folder replaced in one atomic step, and what a killed run
left behind cleaned up by the next.

* :func:`exclusive` holds a lock on an output folder for a whole command (a second command
  writing the same folder is refused at once, naming the first's process), creates the missing
  parents and removes those it created if nothing was written into them, and, while it holds
  the lock, recovers or removes the staging and set-aside folders a killed run left beside the
  folder (one line on stderr says what it did).
* :func:`exchange` swaps two folders in one step (Linux ``renameat2(RENAME_EXCHANGE)``), so
  that there is never a moment without the output folder; where the system or the file system
  lacks it, two renames, and a kill between them is repaired by the next :func:`exclusive`.

The lock is ``fcntl.flock`` on a file ``.NAME.lock`` beside the folder: the kernel releases it
when its holder dies however it dies (SIGKILL, the OOM killer), so a lock is never stale, and
the file itself is removed by its holder on the way out (the protocol below keeps that
race-free). ``flock`` needs no dependency; a lock library would wrap the same call.

Why an exchange rather than a symbolic link flipped by one rename: with a link the output
folder would be a link to a hidden versioned folder, which changes what the user sees and
copies (``cp -r``, ``rsync``, ``rm -r`` and archive tools treat a link differently from the
folder), and a folder given as ``--out`` that already exists as a real folder could not be
replaced by one rename. The exchange keeps a real folder at the name and costs one system call.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import functools
import inspect
import os
import re
import shutil
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from medusa_sim.errors import ConfigError

#: renameat2's flag that swaps the two names atomically (linux/fs.h), and "relative to the
#: current directory" for its folder arguments (the paths given are absolute).
RENAME_EXCHANGE = 2
AT_FDCWD = -100

_HELD: dict[str, int] = {}  # folder -> the thread (ident) of this process that holds its lock
_HELD_LOCK = threading.Lock()


def lock_path(out: Path) -> Path:
    """The lock file of an output folder: ``.NAME.lock`` beside it."""
    return out.parent / f".{out.name}.lock"


def _renameat2():
    """libc's renameat2, or None where libc has none (not Linux, or a glibc before 2.28)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        function = libc.renameat2
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    function.restype = ctypes.c_int
    return function


_RENAMEAT2 = _renameat2() if sys.platform.startswith("linux") else None


def exchange(a: Path, b: Path) -> bool:
    """Swap the folders ``a`` and ``b`` (both must exist) in one atomic step.

    Returns:
        True when swapped; False where the system or the file system cannot (nothing changed:
        the caller falls back to two renames).

    Raises:
        OSError: the swap failed for another reason (a missing folder, no permission).
    """
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(a), None, str(b))


def replace_folder(stage: Path, out: Path) -> None:
    """Make the staging folder ``out``; the old ``out`` (if any) ends in ``stage``'s place, for
    the caller to remove. One atomic exchange where supported; else the old folder is set aside
    in ``.NAME.old-*`` first (a kill between the two renames leaves it there, and the next
    :func:`exclusive` puts it back)."""
    if not out.exists():
        os.replace(stage, out)
        return
    if exchange(stage, out):
        return
    import tempfile

    aside = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    os.replace(out, aside / out.name)
    os.replace(stage, out)
    shutil.rmtree(aside, ignore_errors=True)


#: The name tempfile.mkdtemp gives a staging or set-aside folder: ``.NAME.staging-`` or
#: ``.NAME.old-`` and eight letters, digits or underscores.
_TEMP_SUFFIX = re.compile(r"(staging|old)-[a-z0-9_]{8}")


def _leftovers(out: Path) -> Iterator[Path]:
    """Staging and set-aside folders of ``out`` (beside it, and inside it for added files)."""
    for folder in (out.parent, out):
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            name = path.name
            if (name.startswith(f".{out.name}.") and _TEMP_SUFFIX.fullmatch(name[len(out.name) + 2:])
                    and path.is_dir() and not path.is_symlink()):
                yield path


def recover(out: Path) -> str | None:
    """Put back a folder a killed run set aside, and remove the staging and set-aside folders
    it left (call it holding the lock: no other writer is then running).

    Returns:
        A one-line account of what was done, or None if there was nothing.
    """
    done, removed = [], []
    for path in sorted(_leftovers(out)):  # first the folder set aside, if it is missing
        if ".old-" in path.name and not out.exists() and (path / out.name).is_dir():
            os.replace(path / out.name, out)
            done.append(f"restored {out} from {path.name}")
    for path in sorted(_leftovers(out)):  # then what is left, beside it and inside it
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path.name)
    if removed:
        done.append(f"removed {', '.join(removed)}")
    return None if not done else f"medusa-sim: a run was killed while writing {out}: {'; '.join(done)}"


def _make_parents(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; the ones created here, deepest first."""
    missing = []
    while not folder.exists():
        missing.append(folder)
        folder = folder.parent
    created = []
    for path in reversed(missing):
        try:
            path.mkdir()
        except FileExistsError:  # another process made it meanwhile: not ours to remove
            continue
        except OSError as exc:
            _remove_empty(created[::-1])
            raise ConfigError(f"--out {path}: cannot create the folder ({exc.strerror})") from None
        created.append(path)
    return created[::-1]


def _remove_empty(folders: list[Path]) -> None:
    """Remove the folders (deepest first) that are empty; stop at the first that is not."""
    for path in folders:
        try:
            path.rmdir()
        except OSError:
            return


def _holder(path: Path) -> str:
    """The process id the lock file names, as text ('' if unreadable)."""
    try:
        pid = path.read_text().strip()
    except OSError:
        return ""
    return f" (process {pid})" if pid.isdigit() else ""


def _take(path: Path, out_dir: str | os.PathLike) -> int:
    """Open and lock the lock file; its descriptor.

    The file may have been removed by the holder between our open and our lock (its holder
    unlinks it before unlocking): then we locked a file no one else can find, and try again on
    the file now at the path.

    Raises:
        ConfigError: another process holds it, or the file cannot be made.
        FileNotFoundError: its folder is gone (a parent another writer made and removed on its
            way out: the caller makes it again).
    """
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except FileNotFoundError:
            if not path.parent.is_dir():
                raise
            raise ConfigError(f"--out {out_dir}: cannot write there (no file can be made in {path.parent})") from None
        except OSError as exc:
            raise ConfigError(f"--out {out_dir}: cannot write there ({exc.strerror}: {path})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ConfigError(f"--out {out_dir}: another medusa-sim{_holder(path)} is writing this folder; "
                              "wait for it to end, or choose another folder") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)


@contextmanager
def exclusive(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Hold the output folder's lock for the block (re-entrant in the thread that holds it).

    On entry: the folder is checked (:func:`medusa_sim.output.outputs.check_writable`), its
    missing parents created, the lock taken and a killed run's leftovers dealt with
    (:func:`recover`). On exit, however the block ends: the lock file removed, the lock
    released, and the parents created on entry removed if they are empty (an interrupted or
    failed run leaves no folder behind).

    Yields:
        The folder's absolute path.

    Raises:
        ConfigError: the folder cannot be written, or another process (or another thread of this
            one) is writing it.
    """
    from medusa_sim.output.outputs import check_writable

    out = check_writable(out_dir).absolute()
    key = str(out)
    me = threading.get_ident()
    with _HELD_LOCK:
        holder = _HELD.get(key)
    if holder is not None and holder != me:
        raise ConfigError(f"--out {out_dir}: another thread of this process is writing this folder")
    if holder == me:  # taken by an outer block of this thread (the command's, then the writer's)
        yield out
        return
    from medusa_sim.output.outputs import signals_held

    created: list[Path] = []  # deepest first
    taken: list[int] = []  # the lock file's descriptor, once held
    path = lock_path(out)
    try:
        with signals_held():  # a SIGINT or SIGTERM now would lose track of a parent made or the lock taken
            for tries_left in range(100, 0, -1):
                created[:0] = _make_parents(out.parent)
                try:
                    taken.append(_take(path, out_dir))
                    break
                except FileNotFoundError:  # the parent went between the two (another writer's): make it again
                    if tries_left == 1:
                        raise ConfigError(f"--out {out_dir}: its folder {out.parent} keeps disappearing") from None
            with _HELD_LOCK:
                _HELD[key] = me
        note = recover(out)
        if note:
            print(note, file=sys.stderr)
        yield out
    finally:
        with _HELD_LOCK:
            if _HELD.get(key) == me:
                del _HELD[key]
        if taken:
            with contextlib.suppress(OSError):
                os.unlink(path)  # before the unlock: a process that opened it meanwhile sees it is gone
            os.close(taken[0])
        _remove_empty(created)


def writes_folder(parameter: str) -> Callable:
    """Decorate a function that computes and then writes an output folder (validate, sweep): it
    holds the folder's lock (:func:`exclusive`) for the whole call, so that a second writer is
    refused before it computes anything rather than after.

    Args:
        parameter: the name of the function's argument that is the folder.
    """
    def decorate(function: Callable) -> Callable:
        signature = inspect.signature(function)

        @functools.wraps(function)
        def holding(*args, **kwargs):
            with exclusive(signature.bind(*args, **kwargs).arguments[parameter]):
                return function(*args, **kwargs)

        return holding

    return decorate

