"""``analyze`` writes, byte for byte, what it wrote before the statistics became typed records.

``tests/data/synthetic_analysis/<case>/`` was written by ``tests/data/make_synthetic_analysis.py``
on main before issue 16's change (commit f9aca0e); this test reruns each case and compares
``stats.json`` (with its ``reproduction`` entry), ``tables.md`` and every CSV. The recorded
files are never edited to make the test pass. They were recorded again once, after issue 16's
vocabulary renamed the metrics ``overrides`` → ``override_rate`` and ``overrides_per_length``
→ ``override_rate_per_length`` (keys, CSV cells and the figure's file name), once a check had
shown the new files equal to the old ones with those names replaced, every value
byte-identical; and once more when issue 15 added ``"decision_times": []``, ``"workload": []`` and
``"order_effects": {}`` to ``stats.json``, every other key and file unchanged; and once more
when issue 17 computed the ANOVAs, the t-tests and Holm's correction in numpy instead of
pingouin, once a check had shown every number of the new files within 3e-13 (relative) of the
old one and every other cell, key and file identical (the tests of
``tests/analysis/test_anova_reference.py`` hold the new code to pingouin itself); and once
more when the Greenhouse–Geisser ε, Cronbach's alpha and their covariances stopped summing
through BLAS, whose order depends on the CPU (the recording had failed on an AMD machine: a
p_gg differed in its 16th digit), once a check had shown 109 numbers within 8e-15 (relative)
of the old ones and every other character of every file identical.

Since then the files are the same on every CPU: the last test reruns every case with OpenBLAS
held to its oldest x86-64 kernel.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
from threadpoolctl import threadpool_info

DATA = Path(__file__).resolve().parents[1] / "data"
RECORDED = DATA / "synthetic_analysis"


def _maker() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "make_analysis", DATA / "make_synthetic_analysis.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MAKER = _maker()


@pytest.mark.parametrize("case", list(MAKER.CASES))
def test_output_equals_the_recording(case: str, tmp_path: Path) -> None:
    written = MAKER.run(case, tmp_path)
    recorded = sorted((RECORDED / case).iterdir())
    assert [p.name for p in written] == [p.name for p in recorded]
    different = [p.name for p in recorded if (tmp_path / p.name).read_bytes() != p.read_bytes()]
    assert different == [], f"{case}: differs from the recording in {different}"


def _numpy_uses_openblas() -> bool:
    return any(
        info.get("internal_api") == "openblas" and "numpy" in info.get("filepath", "")
        for info in threadpool_info()
    )


@pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64") or not _numpy_uses_openblas(),
    reason="OPENBLAS_CORETYPE=Prescott names an x86-64 kernel of OpenBLAS",
)
def test_the_recording_does_not_depend_on_the_blas_kernel(tmp_path: Path) -> None:
    # OpenBLAS picks its kernel by the CPU, and each kernel sums a matrix product in its own
    # order; Prescott (SSE3, no FMA) sums unlike the AVX2 kernels of today's machines.
    maker = str(DATA / "make_synthetic_analysis.py")
    env = {**os.environ, "OPENBLAS_CORETYPE": "Prescott"}
    done = subprocess.run([sys.executable, maker, str(tmp_path)], env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode()
    different = [
        f"{case}/{p.name}"
        for case in MAKER.CASES
        for p in sorted((RECORDED / case).iterdir())
        if (tmp_path / case / p.name).read_bytes() != p.read_bytes()
    ]
    assert different == [], f"another BLAS kernel changes the recorded {different}"
