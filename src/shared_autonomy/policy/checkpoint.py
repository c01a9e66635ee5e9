"""The policy checkpoint file: weights as arrays, architecture and names in a JSON header.

A checkpoint is an explicit archive (:mod:`shared_autonomy.policy.archive`): one array per
weight tensor (float32, named as in the torch state dict) and a header with the format name,
:data:`CHECKPOINT_VERSION`, the observation width, :class:`PolicyConfig`, the encoder and
layout names, the sha256 of the weights, the sha256 of those architecture fields
(``architecture_sha256``: an edited temperature or activation is refused, not loaded) and
free metadata (training seed, steps …). Loading checks the format, the version and the
hashes, and never executes anything.

Files of format version 1 (a ``torch.save`` dictionary; the shipped base policies and the
policies cached or pre-trained by earlier versions) are still read, by ``torch.load`` with
``weights_only=True``: torch's restricted reader, which builds tensors and plain containers
only. Every file written now is version 2.

>>> policy = Policy(47, seed=0)
>>> policy_from_bytes(policy_to_bytes(policy)).weights_sha256() == policy.weights_sha256()
True
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from shared_autonomy.errors import ConfigError
from shared_autonomy.policy.archive import (
    CheckpointError,
    check_format,
    read_archive,
    write_archive,
)
from shared_autonomy.policy.network import Policy, PolicyConfig, weights_hash

#: Name written into every checkpoint, so a stray file is recognised as foreign.
CHECKPOINT_FORMAT = "shared-autonomy-policy"
#: Version of the checkpoint layout written now; a file of another version is refused
#: (version 1, the torch format of earlier releases, is still read).
CHECKPOINT_VERSION = 2
_TORCH_VERSION = 1
_FIX = "re-create it with Policy.save or `shared-autonomy pretrain`"
"""The fix every refusal of a checkpoint file offers."""


def policy_parts(
    policy: Policy, metadata: Mapping[str, Any] | None = None
) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """The checkpoint's header and weight arrays (also embedded in a study's run state)."""
    state = policy.state_dict()
    header = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "obs_dim": policy.obs_dim,
        "config": policy.config.to_dict(),
        "encoder": policy.encoder_name,
        "layout": policy.layout_name,
        "sha256": weights_hash(state),
        "metadata": {**policy.metadata, **dict(metadata or {})},
    }
    header["architecture_sha256"] = architecture_hash(header)
    return header, {name: tensor.numpy() for name, tensor in state.items()}


ARCHITECTURE = ("obs_dim", "config", "encoder", "layout")
"""The header fields that decide what the weights compute, which ``architecture_sha256``
covers (``metadata`` is free notes and stays editable)."""


def architecture_hash(header: Mapping[str, Any]) -> str:
    """sha256 of the header's :data:`ARCHITECTURE` fields, as canonical JSON."""
    fields = {name: header.get(name) for name in ARCHITECTURE}
    text = json.dumps(fields, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def policy_from_parts(
    header: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]], what: str
) -> Policy:
    """The policy of a header and its weight arrays, checked against the recorded hash."""
    check_format(header, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, what, _FIX)
    weights = {name: torch.from_numpy(np.array(array)) for name, array in arrays.items()}
    return _build(header, weights, what)


def policy_to_bytes(policy: Policy, metadata: Mapping[str, Any] | None = None) -> bytes:
    """The checkpoint file's contents."""
    return write_archive(*policy_parts(policy, metadata))


def policy_from_bytes(data: bytes, what: str = "policy checkpoint") -> Policy:
    """The policy a checkpoint's bytes hold (format 2, or the torch format 1).

    Raises:
        CheckpointError: unreadable bytes, another format or version, or a failed hash.
    """
    if _is_torch_file(data):
        policy = _from_torch(data, what)
    else:
        header, arrays = read_archive(data, what)
        policy = policy_from_parts(header, arrays, what)
    if not policy.parameters_finite():  # it would fail at its first decision, blaming the mask
        raise CheckpointError(
            f"{what} holds weights that are NaN or infinite, so its every decision would be "
            f"too: restore the file, or {_FIX}"
        )
    return policy


def save_policy(
    policy: Policy, path: str | Path, metadata: Mapping[str, Any] | None = None
) -> Path:
    """Write ``policy``'s checkpoint to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = policy_to_bytes(policy, metadata)
    handle, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; a checkpoint is shareable
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_policy(path: str | Path) -> Policy:
    """Read the checkpoint file at ``path`` (see :func:`policy_from_bytes`)."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(
            f"policy checkpoint {str(path)!r} is a folder: give the checkpoint file in it"
        )
    if not path.is_file():
        raise CheckpointError(f"policy checkpoint {str(path)!r} does not exist")
    return policy_from_bytes(path.read_bytes(), f"policy checkpoint {str(path)!r}")


def _is_torch_file(data: bytes) -> bool:
    """A ``torch.save`` zip: its members sit in one folder, beside a ``data.pkl``."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            return any(name.endswith("/data.pkl") for name in archive.namelist())
    except (zipfile.BadZipFile, NotImplementedError):  # a damaged "version needed" field
        return False


def _from_torch(data: bytes, what: str) -> Policy:
    """A format-1 file: a ``torch.save`` dictionary, read by torch's weights-only reader."""
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as error:
        raise CheckpointError(
            f"{what} is not readable ({type(error).__name__}: {error}); {_FIX}"
        ) from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"{what} is not a shared-autonomy policy checkpoint")
    check_format(payload, CHECKPOINT_FORMAT, _TORCH_VERSION, what, _FIX)
    weights = payload.get("weights")
    if not isinstance(weights, Mapping) or not all(
        isinstance(v, torch.Tensor) for v in weights.values()
    ):
        raise CheckpointError(
            f"{what}: field 'weights' must map parameter names to tensors, it is "
            f"{type(weights).__name__}; the file is damaged: restore it, or {_FIX}"
        )
    return _build(payload, weights, what)


def _build(header: Mapping[str, Any], weights: Mapping[str, torch.Tensor], what: str) -> Policy:
    digest = weights_hash(weights)
    if digest != header.get("sha256"):
        raise CheckpointError(
            f"{what} fails its integrity check: sha256 of the weights is {digest[:12]}…, the "
            f"file records {str(header.get('sha256'))[:12]}…; the file is corrupt or was "
            "edited: restore it or retrain"
        )
    recorded = header.get("architecture_sha256")  # absent in files written before it
    try:
        found = None if recorded is None else architecture_hash(header)
    except (TypeError, ValueError):  # a field JSON cannot hold
        found = "unreadable"
    if found != recorded:
        raise CheckpointError(
            f"{what} fails its integrity check: its architecture fields "
            f"({', '.join(ARCHITECTURE)}) do not match their recorded sha256; the file is "
            "corrupt or was edited: restore it or retrain"
        )
    metadata = header.get("metadata", {})
    if not isinstance(metadata, Mapping):
        raise CheckpointError(f"{what}: field 'metadata' = {metadata!r} must be an object")
    try:
        policy = Policy(
            obs_dim=int(header["obs_dim"]),
            config=PolicyConfig.from_dict(header["config"]),
            encoder_name=str(header["encoder"]),
            layout_name=str(header["layout"]),
            seed=0,
        )
        policy.load_state_dict(weights)
    except (KeyError, TypeError, ValueError, RuntimeError, ConfigError) as error:
        raise CheckpointError(
            f"{what}: the weights do not fit the recorded architecture, or a field is "
            f"missing or malformed ({type(error).__name__}: {error})"
        ) from None
    policy.metadata = dict(metadata)
    return policy
