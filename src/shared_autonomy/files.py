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
>>> sorted(p.name for p in folder.iterdir())
['new', 'table.csv']
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from shared_autonomy.errors import ConfigError


def check_out(path: str | Path, example: str = "population.toml") -> Path:
    """``path`` as an output file (its folder made), refused if it cannot be one.

    Raises:
        ConfigError: ``path`` is a folder, its folder cannot be created, or it (or its folder)
            is not writable.
    """
    out = Path(path)
    if out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a folder: give a file name, e.g. {example}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"--out {str(out)!r}: cannot create its folder ({error})") from None
    if not os.access(out.parent, os.W_OK):
        raise ConfigError(f"--out {str(out)!r}: its folder is not writable")
    if out.exists() and not os.access(out, os.W_OK):
        raise ConfigError(f"--out {str(out)!r} is not writable: give another path")
    return out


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
