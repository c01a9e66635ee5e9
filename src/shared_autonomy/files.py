"""Output files, checked before the work that writes them (a bad ``--out`` found after an hour
of training or fitting would lose its result).

>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> check_out(folder / "new" / "pi0.pt").name
'pi0.pt'
>>> check_out(folder, example="pi0.pt")
Traceback (most recent call last):
...
shared_autonomy.errors.ConfigError: --out '...' is a folder: give a file name, e.g. pi0.pt
>>> with replacing(folder / "table.csv") as partial:
...     _ = partial.write_text("a,b\\n1,2\\n")
>>> sorted(p.name for p in folder.iterdir())  # check_out made no folder "new"
['table.csv']
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from shared_autonomy.errors import ConfigError


def check_out(path: str | Path, example: str = "population.toml") -> Path:
    """``path`` as an output file, refused if it cannot be one. Nothing is created: a command
    refused later (its input checked after this) leaves no folder; the writer makes it.

    Raises:
        ConfigError: ``path`` is a folder, its folder cannot be created, or it (or its folder)
            is not writable.
    """
    out = Path(path)
    if out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a folder: give a file name, e.g. {example}")
    _creatable(out.parent, f"--out {str(out)!r}: its folder")
    if out.exists() and not os.access(out, os.W_OK):
        raise ConfigError(f"--out {str(out)!r} is not writable: give another path")
    return out


def check_folder(path: str | Path, flag: str = "--out") -> Path:
    """``path`` as an output folder, refused now if it could not be made or written later
    (a study of an hour would otherwise end in that error); nothing is created.

    >>> import tempfile, pathlib
    >>> check_folder(pathlib.Path(tempfile.mkdtemp()) / "a" / "b").name
    'b'
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{flag} {str(out)!r} is a file, not a folder: give a folder")
    _creatable(out, f"{flag} {str(out)!r}")
    return out


def _creatable(folder: Path, what: str) -> None:
    """Refuse a folder that neither is a writable folder nor can be made in one."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"{what} cannot be made: {str(existing)!r} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"{what} is not writable ({str(existing)!r} is not)")


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A file to write in place of ``path``: it becomes ``path`` when the block ends, and is
    removed if the block raises, so ``path`` is always the old file or the whole new one (an
    interrupted write never leaves half of it). Created by ``open``, it keeps the umask's mode.
    """
    out = Path(path)
    partial = out.with_name(f".{out.name}.{os.getpid()}.partial")
    try:
        yield partial
        os.replace(partial, out)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


@contextmanager
def staging_folder(out: Path, prefix: str) -> Iterator[Path]:
    """A fresh folder inside the output folder ``out`` (made if need be) to write a set of
    files into before :func:`publish` moves them in; removed, with whatever is left in it,
    when the block ends. An interrupted writer so leaves ``out`` as it was.

    Raises:
        ConfigError: ``out`` is a file, or cannot be made.
    """
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a file, not a folder: give a folder to write")
    try:
        out.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=prefix, dir=out))
    except OSError as error:
        raise ConfigError(f"--out {str(out)!r}: cannot create the folder ({error})") from None
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def publish(staging: Path, out: Path, names: Sequence[str], stale: Iterable[str] = ()) -> None:
    """Move the files ``names`` from ``staging`` into ``out``, in their order, then remove the
    files ``stale`` names that this set does not (an earlier set's: never one it wrote)."""
    for name in names:
        os.replace(staging / name, out / name)
    for name in sorted(set(stale) - set(names)):
        (out / name).unlink(missing_ok=True)


_SIGNATURES = (
    (b"SQLite format 3\x00", "a SQLite database (a study database?)"),
    (b"PK\x03\x04", "a zip archive (a policy checkpoint?)"),
    (b"\x80", "a Python pickle"),
)
"""How the binary files a user may pass for a text file begin, and what they are."""


def read_text(path: Path, what: str, error: type[ConfigError] = ConfigError) -> str:
    """The UTF-8 text of ``path`` (a byte-order mark, as some editors write, dropped); a
    binary file is refused saying what it looks like, instead of "save it as UTF-8".

    Raises:
        FileNotFoundError, IsADirectoryError: as :meth:`Path.read_bytes` (the callers name
            the flag).
        ConfigError: (``error``) a file that is not UTF-8 text.
    """
    data = path.read_bytes()
    for signature, kind in _SIGNATURES:
        if data.startswith(signature):
            raise error(f"{what} {str(path)!r} is {kind}, not a text file: give the .toml file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as failure:
        raise error(
            f"{what} {str(path)!r} is not UTF-8 text (byte {failure.start}): give a text file "
            "saved as UTF-8"
        ) from None
