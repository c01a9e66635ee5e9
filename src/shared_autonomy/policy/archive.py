"""Explicit archives: named arrays plus a JSON header, read without executing anything.

A checkpoint (a policy file, a study run's resume state) is data, never code: a zip of
``.npy`` arrays (``numpy.lib.format``, read with ``allow_pickle=False``, so an object array is
refused) and one member ``__header__`` holding UTF-8 JSON: the format's name, its version and
every setting. Reading a file someone else wrote therefore cannot run code, and renaming a
class breaks nothing stored. Members are written in name order with a fixed timestamp, so the
same state always gives the same bytes.

>>> import numpy as np
>>> data = write_archive({"format": "demo", "format_version": 1}, {"w": np.eye(2)})
>>> header, arrays = read_archive(data, "demo archive")
>>> header["format"], arrays["w"].tolist()
('demo', [[1.0, 0.0], [0.0, 1.0]])
>>> read_archive(b"\\x80\\x04K\\x01.", "demo archive")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
shared_autonomy.policy.archive.CheckpointError: demo archive is a Python pickle, which is ...
"""

from __future__ import annotations

import functools
import io
import json
import struct
import zlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.errors import SharedAutonomyError

#: Name of the archive member holding the JSON header.
HEADER = "__header__"

_EPOCH = (1980, 1, 1, 0, 0, 0)  # zip's earliest date: the bytes do not depend on the clock


class CheckpointError(SharedAutonomyError):
    """A checkpoint is unreadable, of another format version, fails its hash, or is a pickle."""


def is_pickle(data: bytes) -> bool:
    """True for the bytes of a Python pickle (protocol 2 or later starts with ``0x80``)."""
    return data[:1] == b"\x80"


def write_archive(header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]]) -> bytes:
    """The archive of ``arrays`` (numeric or boolean) and the JSON-able ``header``."""
    if HEADER in arrays:
        raise CheckpointError(f"array name {HEADER!r} is reserved")
    text = json.dumps(dict(header), sort_keys=True, allow_nan=True)
    members = [(f"{HEADER}.npy", _npy(_text_array(text)))]
    members += [(f"{name}.npy", _npy(arrays[name])) for name in sorted(arrays)]
    return stored_zip(members)


_LOCAL = struct.Struct("<4s5H3L2H")
_CENTRAL = struct.Struct("<4s6H3L5H2L")
_END = struct.Struct("<4s4H2LH")
_VERSION = 20  # "2.0": what a stored member needs (no zip64: an archive stays below 4 GiB)
_MADE_BY = 3 << 8 | _VERSION  # made on Unix
_DOS_DATE = (_EPOCH[0] - 1980) << 9 | _EPOCH[1] << 5 | _EPOCH[2]
_MODE = 0o600 << 16  # -rw-------, as zipfile marks what writestr stores


def stored_zip(members: Sequence[tuple[str, bytes]]) -> bytes:
    """A zip of ``(name, data)`` members, stored uncompressed, dated :data:`_EPOCH`: the bytes
    :mod:`zipfile` writes for them (its ``writestr`` with ``ZIP_STORED``), assembled in one
    pass (``zipfile`` costs about 70 µs a member in Python, most of a checkpoint's archive).

    >>> import zipfile
    >>> data = stored_zip([("a.npy", b"hello"), ("b.npy", b"")])
    >>> with zipfile.ZipFile(io.BytesIO(data)) as z:
    ...     z.read("a.npy"), z.namelist()
    (b'hello', ['a.npy', 'b.npy'])
    """
    parts: list[bytes] = []
    central: list[bytes] = []
    offset = 0
    for name, data in members:
        encoded = name.encode("utf-8")
        flags = 0 if encoded.isascii() else 0x800  # bit 11: the name is UTF-8
        crc, size = zlib.crc32(data), len(data)
        if offset + size >= 0xFFFFFFFF:
            raise CheckpointError(f"archive member {name!r} ends beyond 4 GiB (no zip64 here)")
        local = _LOCAL.pack(
            b"PK\x03\x04", _VERSION, flags, 0, 0, _DOS_DATE, crc, size, size, len(encoded), 0
        )
        entry = _CENTRAL.pack(
            b"PK\x01\x02", _MADE_BY, _VERSION, flags, 0, 0, _DOS_DATE, crc, size, size,
            len(encoded), 0, 0, 0, 0, _MODE, offset,
        )  # fmt: skip
        central.append(entry + encoded)
        parts += [local, encoded, data]
        offset += len(local) + len(encoded) + size
    directory = b"".join(central)
    end = _END.pack(b"PK\x05\x06", 0, 0, len(members), len(members), len(directory), offset, 0)
    return b"".join([*parts, directory, end])


def read_archive(data: bytes, what: str) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """The header and arrays of an archive written by :func:`write_archive`.

    ``what`` names the archive in messages (``"policy checkpoint 'pi0.pt'"``).

    Raises:
        CheckpointError: the bytes are a pickle (refused unread), not an archive, or hold an
            object array or no header.
    """
    if is_pickle(data):
        raise CheckpointError(
            f"{what} is a Python pickle, which is never loaded (its bytes could run any code); "
            "it was written by an earlier shared-autonomy or by someone else"
        )
    if not data.startswith(b"PK"):  # numpy would read any other bytes as a refused pickle
        raise CheckpointError(
            f"{what} is not a shared-autonomy checkpoint (not a zip archive): give a file "
            "written by `shared-autonomy pretrain` or Policy.save"
        )
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            names = set(archive.files)
            if HEADER not in names:
                raise CheckpointError(_no_header(what, names))
            arrays = {name: archive[name] for name in sorted(names - {HEADER})}
            text = bytes(archive[HEADER]).decode("utf-8")
        header = json.loads(text)
    except CheckpointError:
        raise
    except Exception as error:
        raise CheckpointError(
            f"{what} is not readable ({type(error).__name__}: {error}): the file is damaged "
            "(cut short by a full disk or an interrupted copy?): restore it, or write it again"
        ) from None
    if not isinstance(header, dict):
        raise CheckpointError(f"{what}: its header is {type(header).__name__}, not an object")
    return header, arrays


def check_format(
    header: Mapping[str, Any], name: str, version: int | tuple[int, ...], what: str, fix: str
) -> None:
    """Refuse a header of another format, or of a version of this one not in ``version``
    (one version, or the tuple of those still read)."""
    if header.get("format") != name:
        raise CheckpointError(
            f"{what} is not a {name} archive (field 'format' should be {name!r}): {fix}"
        )
    versions = (version,) if isinstance(version, int) else version
    found = header.get("format_version")
    if isinstance(found, bool) or found not in versions:
        shown = " or ".join(str(v) for v in versions)
        raise CheckpointError(
            f"{what} has format_version = {found!r}; this version of shared-autonomy reads "
            f"format_version {shown}: {fix}"
        )


def _no_header(what: str, names: set[str]) -> str:
    """Why a zip without a header is refused, and what to do: a Stable-Baselines3 model
    (``policy.pth`` beside ``data``) is converted, anything else is not a checkpoint."""
    if {"data", "policy.pth"} <= names:
        return (
            f"{what} is a Stable-Baselines3 model, not a shared-autonomy checkpoint: convert it "
            "once with Policy.from_sb3(PATH).save('pi0.pt') and give that file (README, "
            '"Plugging in your own task, policy or robot")'
        )
    return (
        f"{what} is a zip archive without a {HEADER} member, not a shared-autonomy checkpoint: "
        "give a file written by `shared-autonomy pretrain` or Policy.save"
    )


def _text_array(text: str) -> NDArray[np.uint8]:
    return np.frombuffer(text.encode("utf-8"), dtype=np.uint8)


def _npy(array: NDArray[Any]) -> bytes:
    """The ``.npy`` file of a numeric or boolean array (format 1.0, C order): what
    ``np.save`` writes, from a header made once per dtype and shape (numpy's ``write_array``
    formats it anew and streams the data through an iterator, several times slower for the
    small arrays a checkpoint holds)."""
    array = np.asarray(array)
    if array.dtype.hasobject:  # what write_array(allow_pickle=False) refuses too
        raise CheckpointError(
            f"an array of dtype {array.dtype} cannot be stored: it needs a pickle"
        )
    return _npy_header(array.dtype, array.shape) + np.ascontiguousarray(array).tobytes()


@functools.lru_cache(maxsize=512)
def _npy_header(dtype: np.dtype[Any], shape: tuple[int, ...]) -> bytes:
    out = io.BytesIO()
    descr = np.lib.format.dtype_to_descr(dtype)
    header = {"descr": descr, "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(out, header)
    return out.getvalue()
