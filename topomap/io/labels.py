"""Place-label files: ``<name> <label>`` per line (the COLD ``places.lst`` format).

Names in a label file may carry an image extension (COLD writes ``t…_a0.1.jpeg CR-A``);
frames are matched on the name without it (:func:`frame_name`), so ``a.jpeg`` labels frame ``a``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from topomap.errors import InputError
from topomap.io.outputs import write_output
from topomap.io.tables import read_text_lines

#: File suffixes read as images (lower case; matching is case-insensitive).
IMAGE_SUFFIXES: frozenset[str] = frozenset(
    {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp"}
)
# Suffixes that frame_name strips: images plus the .npy depth arrays.
_FRAME_SUFFIXES = IMAGE_SUFFIXES | {".npy"}


def frame_name(filename: str) -> str:
    """The frame name of a file name: the name without an image (or ``.npy``) extension.

    Only known extensions are removed, because COLD names contain dots of their own
    (``Path("t1.5_x0.2_y0_a0.1").stem`` would wrongly cut ``.1``).

    Examples
    --------
    >>> frame_name("t1.5_x0.2_y0_a0.1.jpeg"), frame_name("t1.5_x0.2_y0_a0.1"), frame_name("a.PNG")
    ('t1.5_x0.2_y0_a0.1', 't1.5_x0.2_y0_a0.1', 'a')
    """
    name = Path(filename).name
    suffix = Path(name).suffix
    if suffix.lower() in _FRAME_SUFFIXES and len(name) > len(suffix):
        return name[: -len(suffix)]
    return name


def read_label_lines(path: Path, *, raw_names: bool = False) -> list[tuple[str, str, int]]:
    """``(frame name, label, line number)`` of every entry of a label file, in file order.

    Blank lines and lines starting with ``#`` are skipped. The label is the last
    whitespace-separated field, so a name may contain spaces but a label may not. Names are
    frame names (:func:`frame_name`), or the file names as written with ``raw_names=True``.

    Raises
    ------
    InputError
        Missing file, a line without a label, an empty file, or a frame listed twice.
    """
    path = Path(path)
    entries: list[tuple[str, str, int]] = []
    seen: dict[str, int] = {}
    for line, lineno in read_text_lines(path, what="label file"):
        fields = line.rsplit(None, 1)
        if len(fields) != 2:
            raise InputError(path, f"line {lineno}: expected '<name> <label>', got {line!r}")
        written = fields[0].strip()
        name = frame_name(written)
        if name in seen:
            raise InputError(
                path, f"line {lineno}: frame {name!r} is already labelled on line {seen[name]}"
            )
        seen[name] = lineno
        entries.append((written if raw_names else name, fields[1], lineno))
    if not entries:
        raise InputError(path, "label file has no '<name> <label>' lines")
    return entries


def read_labels(path: Path) -> dict[str, str]:
    """Frame name -> place label, in file order (names without image extension).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "labels.txt"
    >>> _ = p.write_text("# a comment\\na.jpeg CR-A\\nb KT\\n")
    >>> read_labels(p)
    {'a': 'CR-A', 'b': 'KT'}
    """
    return {name: label for name, label, _ in read_label_lines(path)}


def labels_for(path: Path, names: Sequence[str]) -> tuple[str, ...]:
    """The label of each frame in ``names``, from the label file ``path``.

    Strict both ways: a frame the file does not label, or a file entry naming no frame, is
    an error (a label file of another sequence must not half-match silently).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "labels.txt"
    >>> _ = p.write_text("b.png KT\\na.png CR\\n")
    >>> labels_for(p, ["a", "b"])
    ('CR', 'KT')
    """
    entries = read_label_lines(path)
    table = {name: label for name, label, _ in entries}
    missing = [n for n in names if n not in table]
    if missing:
        raise InputError(
            path,
            f"no label for {len(missing)} of {len(names)} frames, e.g. {_few(missing)}",
        )
    known = set(names)
    unknown = [(n, ln) for n, _, ln in entries if n not in known]
    if unknown:
        name, lineno = unknown[0]
        raise InputError(
            path,
            f"line {lineno}: {name!r} is not a frame of the sequence "
            f"({len(unknown)} such lines, e.g. {_few([n for n, _ in unknown])})",
        )
    return tuple(table[n] for n in names)


def write_labels(path: Path, names: Iterable[str], labels: Iterable[str]) -> Path:
    """Write ``<name> <label>`` lines that :func:`read_labels` reads back unchanged.

    Examples
    --------
    >>> import tempfile
    >>> p = write_labels(Path(tempfile.mkdtemp()) / "labels.txt", ["a", "b"], ["CR", "KT"])
    >>> read_labels(p)
    {'a': 'CR', 'b': 'KT'}
    """
    path = Path(path)
    names, labels = list(names), list(labels)
    if len(names) != len(labels):
        raise InputError(path, f"{len(labels)} labels for {len(names)} names")
    lines: list[str] = []
    seen: dict[str, int] = {}
    for i, (name, label) in enumerate(zip(names, labels, strict=True)):
        # Refuse what the reader would parse differently instead of writing a file that lies.
        if not label or any(c.isspace() for c in label):
            raise InputError(path, f"label {i} ({label!r}) is empty or contains whitespace")
        if not name or name != name.strip() or name.startswith("#") or "\n" in name:
            raise InputError(path, f"name {i} ({name!r}) cannot be written as a label line")
        if not _utf8(name + label):
            raise InputError(path, f"line {i} ({name!r} {label!r}) is not valid UTF-8 text")
        if frame_name(name) in seen:
            raise InputError(path, f"name {i} ({name!r}) repeats name {seen[frame_name(name)]}")
        seen[frame_name(name)] = i
        lines.append(f"{name} {label}\n")
    return write_output(path, "".join(lines))


def _utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _few(items: Sequence[str], k: int = 3) -> str:
    shown = ", ".join(repr(s) for s in items[:k])
    return shown + (", ..." if len(items) > k else "")
