"""Simulation-based power analysis: how many participants a study of the paper needs.

Before recruiting, run the whole protocol many times with simulated participants and count how
often each test comes out significant (``shared-autonomy power``)::

    from shared_autonomy.power import PowerConfig, run_power
    from shared_autonomy.study import StudyConfig

    config = PowerConfig(StudyConfig(experiments=("EXP-1", "EXP-5")), participants=(6, 10, 16))
    outcome = run_power(config, "power/", workers=2)
    outcome.result.settings[0].power("H1a")      # share of replicates supporting H1a at n = 6

Where each idea lives: ``config`` (:class:`PowerConfig`), ``replicate`` (one simulated study
and its tests at every count), ``summary`` (shares, binomial intervals, the analytic RM-ANOVA
power), ``figure`` (power against participants) and ``run`` (:func:`run_power`: the replicates,
resumed, then ``power.json``, ``power.csv`` and ``power.png``).
"""

from shared_autonomy.power.config import HYPOTHESES, PowerConfig
from shared_autonomy.power.replicate import ReplicateSpec, replicate_seed, run_replicate
from shared_autonomy.power.run import PowerOutcome, run_power, write_power_files
from shared_autonomy.power.summary import (
    Effect,
    PowerResult,
    PowerSetting,
    analytic_power,
    clopper_pearson,
    effect_of,
    summarise,
)

__all__ = [
    "HYPOTHESES",
    "Effect",
    "PowerConfig",
    "PowerOutcome",
    "PowerResult",
    "PowerSetting",
    "ReplicateSpec",
    "analytic_power",
    "clopper_pearson",
    "effect_of",
    "replicate_seed",
    "run_power",
    "run_replicate",
    "summarise",
    "write_power_files",
]
