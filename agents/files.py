"""Atomic file writes: a file is either its old self or its complete new self, never half.

Every output of the project (records, datasets, model files, run configs) is written
through :func:`atomic_write`: to a temporary file in the same folder, flushed and synced,
then moved over the target with :func:`os.replace`, which is atomic on POSIX and Windows
within one file system. A writer killed mid-save leaves the earlier file intact and, at
worst, a hidden ``.<name>.*.tmp`` beside it. :func:`write_text`, :func:`write_json`,
:func:`write_csv` and :func:`copy_file` are built on it; :func:`atomic_path` serves writers
that want a file name (imageio, a model's ``save``).

Two more pieces for outputs: :class:`LineLog`, a file that grows one whole line at a time
(an evaluation's records as its episodes end), and :func:`check_output`, which checks an
output path before any work is done.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

__all__ = [
    "LineLog",
    "atomic_path",
    "atomic_write",
    "check_output",
    "copy_file",
    "interrupts_held",
    "write_csv",
    "write_json",
    "write_text",
]

_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read once: os.umask can only be read by setting it


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on a clean exit it replaces ``path``.

    ``mode``: ``"wb"`` or ``"w"`` (text, UTF-8). On an exception the temporary file is
    removed and ``path`` is left as it was.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"cannot write {str(path)!r}: it is a directory")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, _file_mode(path))
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8"})) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _file_mode(path: Path) -> int:
    """The permissions of the file that replaces ``path``: its own if it exists, else those
    of a new file (``mkstemp`` makes its files private to the owner)."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~_UMASK


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_write(path, "w") as handle:
        handle.write(text)


def write_json(path: str | os.PathLike, value: Any, **dumps_kwargs: Any) -> None:
    """Write ``value`` as JSON (``indent=2`` unless given) to ``path`` atomically."""
    dumps_kwargs.setdefault("indent", 2)
    write_text(path, json.dumps(value, **dumps_kwargs) + "\n")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary file name beside ``path`` (same suffix), for writers that take a name
    (imageio, a model's ``save``); on a clean exit the file written there replaces ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"cannot write {str(path)!r}: it is a directory")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, _file_mode(path))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def copy_file(source: str | os.PathLike, path: str | os.PathLike) -> None:
    """Copy the file ``source`` to ``path`` atomically."""
    with open(source, "rb") as src, atomic_write(path) as dst:
        shutil.copyfileobj(src, dst)


def write_csv(path: str | os.PathLike, header: Sequence[str], rows: Iterable[Sequence]) -> None:
    """Write a CSV file (``header``, then ``rows``; CRLF line ends, as the csv module
    writes them) to ``path`` atomically."""
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow(header)
    writer.writerows(rows)
    with atomic_write(path, "wb") as handle:
        handle.write(text.getvalue().encode("utf-8"))


class LineLog:
    """A text file that grows one line at a time, each line flushed and synced as it is
    written: a writer killed at any moment leaves every earlier line intact and, at worst,
    one torn last line, which :meth:`read` leaves out.

    :param path: the file; it is replaced, atomically, by ``lines`` (e.g. a header)
    :param lines: the file's first lines (without newlines)
    """

    def __init__(self, path: str | os.PathLike, lines: Iterable[str] = ()) -> None:
        self.path = Path(path)
        write_text(self.path, "".join(_one_line(line) for line in lines))
        self._handle: IO[str] | None = self.path.open("a", encoding="utf-8")

    def append(self, line: str) -> None:
        """Add ``line`` (one line, no newline) and push it to the disk; Ctrl-C meanwhile
        takes effect once the line is whole (:func:`interrupts_held`)."""
        if self._handle is None:
            raise ValueError(f"{self.path}: the log is closed")
        text = _one_line(line)
        with interrupts_held():
            self._handle.write(text)
            self._handle.flush()
            os.fsync(self._handle.fileno())

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self) -> LineLog:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @staticmethod
    def read(path: str | os.PathLike) -> list[str]:
        """The complete lines of ``path`` (without newlines); a torn last line is left out."""
        text = Path(path).read_text(encoding="utf-8")
        lines = text.split("\n")
        return lines[:-1]  # the part after the last newline is empty or torn


@contextlib.contextmanager
def interrupts_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back meanwhile, and delivered (Ctrl-C raising
    ``KeyboardInterrupt``) as soon as it ends: what happens inside is never cut in half by
    them. Outside the main thread (where no handler can be set) a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    signals = (signal.SIGINT, signal.SIGTERM)
    before = {s: signal.signal(s, lambda signum, frame: held.append(signum)) for s in signals}
    try:
        yield
    finally:
        for s, handler in before.items():
            # None: a handler set outside Python, which cannot be put back; the default.
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in dict.fromkeys(held):
            signal.raise_signal(s)  # now to its own handler


def _one_line(line: str) -> str:
    if "\n" in line or "\r" in line:
        raise ValueError(f"a log line must not hold a line break, got {line[:60]!r}...")
    return line + "\n"


def check_output(path: str | os.PathLike, *, folder: bool = False, overwrite: bool = False) -> Path:
    """Check that ``path`` can be written, before anything is computed; return it.

    ``ValueError`` naming the problem: ``path`` is a directory (or, with ``folder``, a
    file), a folder on its way is a file or cannot be written to, or ``path`` exists and
    ``overwrite`` is false. Nothing is created.

    :param folder: ``path`` is a folder to write files into (its files are checked by the
        caller)
    """
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise ValueError(f"{str(path)!r} is a file, not a folder")
    if not folder and path.is_dir():
        raise ValueError(f"{str(path)!r} is a directory, not a file")
    if not folder and path.exists() and not overwrite:
        raise ValueError(f"{str(path)!r} exists (pass --force to overwrite it)")
    existing = path if folder and path.is_dir() else path.parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"cannot write {str(path)!r}: {str(existing)!r} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write {str(path)!r}: folder {str(existing)!r} is not writable")
    return path
