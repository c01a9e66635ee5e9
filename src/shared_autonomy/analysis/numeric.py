"""Helpers the statistical tests share: pingouin on first use, quiet numerics, complete cases,
and the matrix sums of the tests in a fixed order.

pingouin is imported on first use: it takes seconds to import and the study command only
needs it at its very end.

:func:`product` and :func:`covariance` are ``a @ b`` and ``np.cov(x, rowvar=False)`` summed
term by term in index order. BLAS sums in an order of its own, chosen per CPU (OpenBLAS
picks its kernel when it loads), so its last bits differ between machines; these give the
same bits on every machine, and so the same ``stats.json``.

>>> finite(float("nan")) is None, finite(2)
(True, 2.0)
>>> a = np.array([[1.0, 2.0], [3.0, 4.0]])
>>> product(a, a).tolist(), covariance(a).tolist()
([[7.0, 10.0], [15.0, 22.0]], [[2.0, 2.0], [2.0, 2.0]])
"""

from __future__ import annotations

import importlib
import math
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import pandas as pd

from shared_autonomy.analysis.results import Exclusion

Array = np.ndarray[Any, Any]


def pingouin() -> Any:
    """The pingouin module, imported on first use."""
    return importlib.import_module("pingouin")


@contextmanager
def quiet() -> Iterator[None]:
    """Silence warnings and floating-point errors inside a pingouin call."""
    # pingouin 0.7 calls pandas APIs that pandas 3 deprecates, and divides by zero on
    # degenerate data (which we detect and report ourselves).
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        yield


def finite(value: object) -> float | None:
    """``value`` as a float, None when it is NaN or infinite."""
    number = float(value)  # type: ignore[arg-type]
    return number if math.isfinite(number) else None


def is_constant(values: np.ndarray[Any, Any]) -> bool:
    """Whether every value is the same (up to rounding at the values' scale)."""
    scale = max(1.0, float(np.max(np.abs(values)))) if values.size else 1.0
    spread = float(np.ptp(values)) if values.size else 0.0
    return spread <= 1e-12 * scale


def product(a: Array, b: Array) -> Array:
    """``a @ b`` with each entry summed over the inner index in order (not by BLAS: see the
    module's docstring). For the tests' small matrices (at most a few dozen rows)."""
    terms: Array = a[:, :, None] * b[None, :, :]
    # A reduction over an axis that is not the innermost adds its slices one after the
    # other, whatever the CPU: numpy sums pairwise only along the innermost axis.
    summed: Array = terms.sum(axis=1)
    return summed


def covariance(values: Array) -> Array:
    """The sample covariance of the columns of ``values`` (``np.cov(values, rowvar=False)``),
    summed over the rows in order (not by BLAS: see the module's docstring)."""
    centred: Array = values - values.mean(axis=0)
    scaled: Array = product(centred.T, centred) / (values.shape[0] - 1)
    return scaled


def complete_cases(
    wide: pd.DataFrame, everyone: Sequence[str]
) -> tuple[pd.DataFrame, tuple[Exclusion, ...]]:
    """Rows of ``wide`` without a missing cell, and who was left out for lacking which cells."""
    wide = wide.reindex(list(everyone))
    missing: np.ndarray[Any, np.dtype[np.bool_]] = wide.isna().to_numpy()
    lacking: np.ndarray[Any, np.dtype[np.bool_]] = np.any(missing, axis=1)
    excluded = tuple(
        Exclusion(str(p), tuple(str(c) for c in wide.columns[missing[row]]))
        for row, p in enumerate(wide.index)
        if lacking[row]
    )
    return wide.loc[~lacking], excluded
