"""
A machine-wide lock per ROS domain, so that two runs on one machine never share a domain.

Discovery alone cannot tell two runs that start at the same moment apart: each looks at the
domain's graph before the other has started a node. A run therefore holds an exclusive
``flock`` on ``domain-<N>.lock`` for the whole run; the kernel releases it when the run closes
the file or its process dies, whatever the cause. The file holds the holder's PID and command,
for the message of the run that is refused.

The folder is ``$HYST_LOCK_DIR`` if set (tests), else ``/tmp/hyst-ros-domains``, created with
mode 1777 so that every user of the machine locks in the same place (ROS domains are shared by
all of them). ROS-free: ``hyst run`` takes the lock before it loads rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import errno
import fcntl
import os
from pathlib import Path
import sys
import time

LOCK_DIR_ENV = 'HYST_LOCK_DIR'
SHARED_LOCK_DIR = Path('/tmp/hyst-ros-domains')
HOLDER_WAIT_S = 1.0  # a new holder writes its PID right after it locks; wait that long for it
MAX_COMMAND_CHARS = 300


def lock_dir() -> Path:
    """Return the folder of the locks: ``$HYST_LOCK_DIR`` if set, else the shared one."""
    value = os.environ.get(LOCK_DIR_ENV, '').strip()
    return Path(value) if value else SHARED_LOCK_DIR


def lock_path(domain_id: int, folder: Path | None = None, namespace: str = '/') -> Path:
    """Return the lock file of ``domain_id`` (of one arm's ``namespace`` in it, if not ``/``)."""
    arm = namespace.strip('/').replace('/', '.')
    name = f'domain-{domain_id}.{arm}.lock' if arm else f'domain-{domain_id}.lock'
    return (lock_dir() if folder is None else folder) / name


@dataclass
class DomainLock:
    """An exclusive lock on one ROS domain, held until :meth:`release` or the process ends."""

    domain_id: int
    path: Path
    _fd: int | None = field(default=None, repr=False)
    _writable: bool = field(default=False, repr=False)

    @property
    def held(self) -> bool:
        """Return whether this object still holds the lock."""
        return self._fd is not None

    def release(self) -> None:
        """Clear the holder's record and release the lock (again: nothing)."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if self._writable:
                os.ftruncate(fd, 0)
        except OSError:
            pass
        finally:
            os.close(fd)  # closing the only descriptor releases the flock

    def __enter__(self) -> DomainLock:
        """Return the lock itself."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Release the lock."""
        self.release()


def _make_folder(folder: Path) -> None:
    if folder != SHARED_LOCK_DIR:
        folder.mkdir(parents=True, exist_ok=True)
        return
    try:
        os.mkdir(folder, 0o1777)
    except FileExistsError:
        return
    os.chmod(folder, 0o1777)  # mkdir's mode is cut by the umask: every user must create here


def _open(path: Path) -> tuple[int, bool]:
    """
    Open (or create) the lock file without following a link; return (fd, writable).

    An existing file is opened without O_CREAT: in a sticky folder the kernel may refuse
    O_CREAT on another user's file (fs.protected_regular). Another user's file that is not
    writable is opened read-only: flock needs no write access.
    """
    flags = os.O_NOFOLLOW | os.O_CLOEXEC
    while True:
        for mode, writable in ((os.O_RDWR, True), (os.O_RDONLY, False)):
            try:
                return os.open(path, mode | flags), writable
            except FileNotFoundError:
                break
            except PermissionError:
                if not writable:
                    raise
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | flags, 0o666)
        except FileExistsError:
            continue  # created by another process in between: open that one
        try:
            os.fchmod(fd, 0o666)  # the umask cut the mode: others write their PID here too
        except OSError:
            pass
        return fd, True


def _command() -> str:
    argv = [Path(sys.argv[0]).name if sys.argv and sys.argv[0] else 'python', *sys.argv[1:]]
    text = ' '.join(argv).replace('\n', ' ')
    return text if len(text) <= MAX_COMMAND_CHARS else text[: MAX_COMMAND_CHARS - 3] + '...'


def try_lock(
    domain_id: int, folder: Path | None = None, namespace: str = '/'
) -> DomainLock | None:
    """
    Take the lock of ``domain_id`` without waiting; return None if another holder has it.

    Another holder is any other open of the file with the lock: another process, or another
    :class:`DomainLock` of this process.

    :raises OSError: if the folder or the file cannot be made or opened.
    """
    path = lock_path(domain_id, folder, namespace)
    _make_folder(path.parent)
    fd, writable = _open(path)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return None
        raise
    if writable:
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f'{os.getpid()} {_command()}\n'.encode(), 0)
        except OSError:
            pass
    return DomainLock(domain_id, path, fd, writable)


def holder(domain_id: int, folder: Path | None = None, namespace: str = '/') -> str:
    """
    Return who holds the lock of ``domain_id`` as 'PID <pid>: <command>', as far as known.

    Waits up to HOLDER_WAIT_S for a holder that has locked but not yet written its record.
    """
    path = lock_path(domain_id, folder, namespace)
    deadline = time.monotonic() + HOLDER_WAIT_S
    while True:
        try:
            text = path.read_text(errors='replace').strip()
        except OSError:
            text = ''
        pid, _, command = text.partition(' ')
        if pid.isdigit():
            return f'PID {pid}: {command}' if command else f'PID {pid}'
        if time.monotonic() >= deadline:
            return 'PID unknown'
        time.sleep(0.05)
