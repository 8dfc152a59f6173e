"""Writing outputs: the one writer behind every file and folder topomap makes.

Maps, exports, CSV tables, figures, rerun recordings, cache entries and simulated sequence
folders are all written here, by these rules:

* **A file is written as ``open()`` would write it.** A regular file, or a new name, is
  written to a temporary file beside it and renamed over it only once complete, so a crash
  or a kill never leaves half a file under the name. A symbolic link is written *through*:
  its target gets the new content and the link stays. A FIFO or a character device
  (``/dev/stdout``, ``/dev/null``, a named pipe) is opened and written directly, never
  replaced by a regular file; ``-`` is standard output. Folders, block devices and sockets
  are refused.
* **Permissions honour the umask**: new files get ``0666 & ~umask`` and new folders
  ``0777 & ~umask`` (the kernel applies the umask at creation, as for ``open()`` and
  ``mkdir``); a replaced file gets the same mode as a new one.
* **Termination cleans up.** While a temporary file or folder exists, SIGTERM and SIGHUP
  (when they have their default action) raise :class:`Terminated`, so ``finally`` blocks
  run and the temporary is removed as on Ctrl-C.
* **Outputs never clobber inputs.** :func:`check_outputs` refuses an output that is one of
  the command's input files (same inode, through links), one that would overwrite a data
  file of an input sequence folder or add an image to its frame folders, and two outputs
  that are one file.

Every refusal and every failure to write is an :class:`~topomap.errors.InputError` naming the
output; a broken pipe stays a :class:`BrokenPipeError` (the CLI exits quietly on it).

Examples
--------
>>> import tempfile
>>> d = Path(tempfile.mkdtemp())
>>> p = write_output(d / "a" / "out.txt", "hello\\n")
>>> p.read_text(), sorted(x.name for x in p.parent.iterdir())
('hello\\n', ['out.txt'])
>>> _ = os.symlink(p, d / "link.txt")
>>> _ = write_output(d / "link.txt", "through the link\\n")
>>> (d / "link.txt").is_symlink(), p.read_text()
(True, 'through the link\\n')
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import stat
import sys
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

from topomap.errors import InputError

if TYPE_CHECKING:
    from topomap.types import Sequence

__all__ = [
    "STDOUT",
    "Terminated",
    "check_outputs",
    "is_stdout",
    "open_output",
    "output_folder",
    "save_figure",
    "termination_raises",
    "write_output",
]

#: The output name that means standard output.
STDOUT = "-"
# signals whose default action kills the process without running ``finally`` blocks
_TERMINATING = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name)
)
# files of a sequence folder that some reader parses (besides the frames): never overwritten
_DATA_SUFFIXES = frozenset({".csv", ".txt", ".json", ".lst", ".npy"})
_TEMP_STEM_BYTES = 100  # of the output's name kept in its temporary's name (NAME_MAX is 255)


class Terminated(SystemExit):
    """Raised in the main thread on SIGTERM or SIGHUP while an output is being written.

    A :class:`SystemExit` (exit status 128 + signal number), so ``except Exception``
    handlers let it pass and ``finally`` blocks run.

    Examples
    --------
    >>> Terminated(signal.SIGTERM).code
    143
    """

    def __init__(self, signum: int) -> None:
        super().__init__(128 + int(signum))
        self.signum = int(signum)


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated(signum)


@contextmanager
def termination_raises() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise :class:`Terminated` instead of killing.

    Only signals left at their default action are taken over (a handler someone installed,
    or an ignored signal, stays as it is), and only in the main thread (where Python runs
    signal handlers); the previous handlers are back when the block ends.

    Examples
    --------
    >>> with termination_raises():
    ...     signal.getsignal(signal.SIGTERM) is _raise_terminated
    True
    >>> signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    True
    """
    taken: list[int] = []
    if threading.current_thread() is threading.main_thread():
        for sig in _TERMINATING:
            if signal.getsignal(sig) is signal.SIG_DFL:
                signal.signal(sig, _raise_terminated)
                taken.append(sig)
    try:
        yield
    finally:
        for sig in taken:
            signal.signal(sig, signal.SIG_DFL)


def is_stdout(path: str | Path | None) -> bool:
    """Whether writing ``path`` writes this process's standard output (``-`` or the same file).

    Examples
    --------
    >>> is_stdout("-"), is_stdout(None)
    (True, False)
    """
    if path is None:
        return False
    if str(path) == STDOUT:
        return True
    try:
        out = os.fstat(sys.stdout.fileno())
        st = os.stat(path)
    except (OSError, ValueError, AttributeError):  # no real stdout (captured, closed)
        return False
    return (st.st_dev, st.st_ino) == (out.st_dev, out.st_ino)


def _temp_name(target: Path, suffix: str) -> Path:
    stem = os.fsdecode(os.fsencode(target.name)[:_TEMP_STEM_BYTES])
    return target.with_name(f".{stem}.{secrets.token_hex(4)}{suffix}")


def _failed(path: str | Path, exc: OSError) -> InputError:
    return InputError(path, f"cannot write ({exc.strerror or exc})")


@contextmanager
def open_output(path: str | Path, *, private: bool = False) -> Iterator[BinaryIO]:
    """A binary file object whose content becomes ``path`` when the block ends without error.

    Parameters
    ----------
    path : str or Path
        The output: a new or regular file (written atomically), a symbolic link (its
        target is written), a FIFO or character device (written directly), or ``-``
        (standard output).
    private : bool
        For topomap's own files (cache entries): the name itself is always replaced by a
        regular file, never followed as a link or written as a device.

    Raises
    ------
    InputError
        ``path`` is a folder, a block device or a socket, or cannot be written (the system's
        reason, e.g. permission denied, no space left).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "x.bin"
    >>> with open_output(p) as f:
    ...     _ = f.write(b"abc")
    >>> p.read_bytes()
    b'abc'
    """
    if not private and is_stdout(path):
        sys.stdout.flush()
        out = sys.stdout.buffer
        yield out
        out.flush()
        return
    path = Path(path)
    try:
        st = os.stat(path, follow_symlinks=not private)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise _failed(path, exc) from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(path, "is a folder (give a file name)")
    if st is not None and not stat.S_ISREG(st.st_mode):
        if private or not (stat.S_ISFIFO(st.st_mode) or stat.S_ISCHR(st.st_mode)):
            raise InputError(path, "is not a regular file, a FIFO or a character device")
        # opened by its own name: /dev/stdout and /proc/self/fd/N are not links to paths
        with termination_raises():
            try:
                with open(path, "wb") as f:
                    yield f
            except BrokenPipeError:
                raise
            except OSError as exc:
                raise _failed(path, exc) from None
        return
    # a link (even a dangling one) is written through: its target is renamed over
    target = path if private else Path(os.path.realpath(path))
    with termination_raises():
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = _temp_name(target, ".tmp")
            # O_EXCL: never an existing file; mode 0666: the kernel applies the umask
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise _failed(path, exc) from None
        try:
            with os.fdopen(fd, "wb") as f:
                yield f
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException as exc:
            tmp.unlink(missing_ok=True)
            if isinstance(exc, OSError) and not isinstance(exc, BrokenPipeError):
                raise _failed(path, exc) from None
            raise


def write_output(path: str | Path, data: bytes | str, *, private: bool = False) -> Path:
    """Write ``data`` (text is UTF-8 encoded) to ``path`` by the rules of :func:`open_output`.

    Frame names that came from file names which are not valid UTF-8 hold surrogate escapes;
    they are written back as the original bytes.

    Examples
    --------
    >>> import tempfile
    >>> p = write_output(Path(tempfile.mkdtemp()) / "t.csv", "name\\nf\\udcff0\\n")
    >>> p.read_bytes()
    b'name\\nf\\xff0\\n'
    """
    blob = data.encode("utf-8", "surrogateescape") if isinstance(data, str) else bytes(data)
    with open_output(path, private=private) as f:
        f.write(blob)
    return Path(path)


def save_figure(fig: Any, path: str | Path, **savefig: Any) -> Path:
    """Save a matplotlib figure to exactly ``path``, its format from the suffix (PNG if none).

    matplotlib alone would append ``.png`` to a name without a suffix and write another
    file than the one named; here the file named is the file written.

    Examples
    --------
    >>> import tempfile
    >>> from matplotlib.figure import Figure
    >>> p = save_figure(Figure(figsize=(1, 1)), Path(tempfile.mkdtemp()) / "figure")
    >>> p.name, p.read_bytes()[:4]
    ('figure', b'\\x89PNG')
    """
    formats = fig.canvas.get_supported_filetypes()
    suffix = Path(path).suffix.lower().lstrip(".") if str(path) != STDOUT else ""
    if suffix and suffix not in formats:
        raise InputError(
            path, f"unknown figure format .{suffix} (one of {', '.join(sorted(formats))})"
        )
    with open_output(path) as f:
        fig.savefig(f, format=suffix or "png", **savefig)
    return Path(path)


@contextmanager
def output_folder(path: str | Path) -> Iterator[Path]:
    """A new temporary folder beside ``path`` that becomes ``path`` when the block succeeds.

    Whatever was at ``path`` (a folder the caller decided may be replaced) is moved aside
    and removed only after the new folder is in place; on any error, termination included,
    the temporary folder is removed and ``path`` is untouched. A symbolic link at ``path``
    is followed (its target folder is replaced).

    Examples
    --------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "seq"
    >>> with output_folder(out) as tmp:
    ...     _ = (tmp / "a.txt").write_text("a")
    >>> sorted(p.name for p in out.iterdir()), len(list(out.parent.iterdir()))
    (['a.txt'], 1)
    """
    path = Path(path)
    target = Path(os.path.realpath(path))
    with termination_raises():
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = _temp_name(target, ".tmp")
            os.mkdir(tmp, 0o777)  # the kernel applies the umask
        except OSError as exc:
            raise _failed(path, exc) from None
        try:
            yield tmp
            if os.path.lexists(target):
                old = _temp_name(target, ".old")
                os.replace(target, old)
                os.replace(tmp, target)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, target)
        except BaseException as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(exc, OSError) and not isinstance(exc, BrokenPipeError):
                raise _failed(path, exc) from None
            raise


def check_outputs(
    outputs: Iterable[str | Path | None],
    inputs: Iterable[str | Path | None] = (),
    *,
    sequences: Iterable[Sequence] = (),
) -> None:
    """Refuse outputs that would overwrite an input or each other, before any work starts.

    Parameters
    ----------
    outputs : paths (None entries are skipped; ``-`` is standard output)
    inputs : paths
        Files and folders the command reads (a map, a pose file, a sequence folder, ...).
    sequences : Sequence
        The input sequences as read: an output may not be one of their frames (images,
        masks, depth, video), land in their frame folders as an image, or replace a data
        file (``.csv``, ``.txt``, ``.json``, ``.lst``, ``.npy``) in their folder.

    Raises
    ------
    InputError
        Naming the output and what it would clobber.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / "map.topomap").write_bytes(b"x")
    >>> try:
    ...     check_outputs([d / "map.topomap"], [d / "map.topomap"])
    ... except InputError as e:
    ...     print(e.problem)
    is also an input of this command (map.topomap): choose another output
    """
    from topomap.io.labels import IMAGE_SUFFIXES

    in_files: dict[tuple[int, int], Path] = {}
    folders: list[Path] = []
    frame_dirs: set[str] = set()

    def add(p: str | Path | None) -> None:
        if p is None or str(p) == STDOUT:
            return
        try:
            st = os.stat(p)
        except (OSError, ValueError):
            return  # an input that does not exist fails when it is read
        if stat.S_ISDIR(st.st_mode):
            folders.append(Path(os.path.realpath(p)))
        elif stat.S_ISREG(st.st_mode):
            in_files[(st.st_dev, st.st_ino)] = Path(p)

    for p in inputs:
        add(p)
    for seq in sequences:
        add(seq.video_path)
        if seq.source and os.path.isdir(seq.source):
            folders.append(Path(os.path.realpath(seq.source)))
        for group in (seq.image_paths, seq.mask_paths or (), seq.depth_paths or ()):
            frame_dirs.update(os.path.realpath(d) for d in {p.parent for p in group})
    frame_folders = {Path(d) for d in frame_dirs}

    seen: dict[Path, Path] = {}
    for out in outputs:
        if out is None or is_stdout(out):
            continue
        try:
            st = os.stat(out)
        except (OSError, ValueError):
            st = None  # a new file (or one the writer will report it cannot write)
        if st is not None and stat.S_ISDIR(st.st_mode):
            raise InputError(out, "is a folder (give a file name)")
        if st is not None and not stat.S_ISREG(st.st_mode):
            continue  # a FIFO or a device is written, never replaced: it clobbers nothing
        real = Path(os.path.realpath(out))
        if real in seen:
            raise InputError(out, f"is given twice as an output (also as {seen[real]})")
        seen[real] = Path(out)
        if st is not None and (st.st_dev, st.st_ino) in in_files:
            name = in_files[(st.st_dev, st.st_ino)].name
            raise InputError(
                out, f"is also an input of this command ({name}): choose another output"
            )
        suffix = real.suffix.lower()
        if real.parent in frame_folders and (st is not None or suffix in IMAGE_SUFFIXES | {".npy"}):
            raise InputError(
                out,
                f"is in the frame folder {real.parent} of an input sequence: choose another output",
            )
        inside = next((f for f in folders if real.is_relative_to(f)), None)
        if inside is not None and st is not None and suffix in _DATA_SUFFIXES | IMAGE_SUFFIXES:
            raise InputError(
                out, f"would overwrite a file of the input sequence {inside}: choose another output"
            )
