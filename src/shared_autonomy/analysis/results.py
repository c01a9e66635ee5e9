"""The statistics as typed records: what :func:`~.stats.compute_stats` returns.

Each test's result is a frozen dataclass whose fields are the numbers pingouin's tests give (None
where a value is undefined, with ``testable`` False and a ``note`` saying why). Nothing here
is JSON: :mod:`~shared_autonomy.analysis.stats_json` turns the records into ``stats.json``
(its keys are these fields, in this order).

>>> test = PairTest("EXP-1", "EXP-5", 0.4, 0.7, -5.0, 9, 0.001, 0.004, True, True)
>>> test.key, test.other("EXP-5"), test.mean_of("EXP-5")
('EXP-1 vs EXP-5', 'EXP-1', 0.7)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from shared_autonomy.analysis.config import AnalysisConfig, pair_key
from shared_autonomy.analysis.timing import DecisionTime
from shared_autonomy.analysis.workload import Workload


@dataclass(frozen=True)
class Exclusion:
    """A participant left out of a test, and the cells (experiments or items) they lack."""

    participant: str
    missing: tuple[str, ...]


@dataclass(frozen=True)
class AnovaResult:
    """One-way repeated-measures ANOVA across the experiments (as pingouin's ``rm_anova``)."""

    F: float | None
    df1: int | None
    """``k − 1``; ``None`` when the design has fewer than 2 participants or experiments."""
    df2: int | None
    """``(k − 1)(n − 1)``; ``None`` as :attr:`df1`."""
    p: float | None
    p_gg: float | None
    """Greenhouse–Geisser corrected p (equal to ``p`` with two experiments)."""
    eps: float | None
    """Greenhouse–Geisser epsilon."""
    n: int
    """Participants in the test."""
    testable: bool
    note: str = ""
    """Why the test is not testable (empty when it is)."""


@dataclass(frozen=True)
class PairTest:
    """A post-hoc paired t-test of ``a`` against ``b``, Holm-corrected across its family."""

    a: str
    b: str
    mean_a: float
    mean_b: float
    t: float | None
    dof: int
    p_unc: float | None
    p_holm: float | None
    significant: bool
    """``p_holm`` below the analysis' alpha."""
    testable: bool
    note: str = ""

    @property
    def key(self) -> str:
        """``a vs b``, the pair's key in :attr:`MetricResult.posthoc`."""
        return pair_key(self.a, self.b)

    def other(self, experiment: str) -> str:
        """The experiment of the pair that is not ``experiment``."""
        return self.b if self.a == experiment else self.a

    def mean_of(self, experiment: str) -> float:
        """The mean of ``experiment``, one of the pair."""
        return self.mean_a if self.a == experiment else self.mean_b


@dataclass(frozen=True)
class MetricResult:
    """One metric at one LH step: the ANOVA and its post-hoc tests (a row of Table 4 or 5)."""

    n: int
    """Participants in the test (those with a value for every tested experiment)."""
    participants: tuple[str, ...]
    experiments: tuple[str, ...]
    """The experiments with any value at this LH step (the others are left out)."""
    excluded: tuple[Exclusion, ...]
    means: Mapping[str, float | None]
    """Per experiment of the study, over the participants in the test."""
    anova: AnovaResult
    significant: bool
    """The ANOVA's gated p (``AnalysisConfig.anova_gate``) below alpha."""
    posthoc: Mapping[str, PairTest]
    """Keyed ``a vs b``; empty unless :attr:`significant`."""


@dataclass(frozen=True)
class InteractionResult:
    """Experiment × LH-step two-way repeated-measures ANOVA of one metric (the interaction)."""

    lh_steps: tuple[int, ...]
    F: float | None
    df1: int | None
    df2: int | None
    p: float | None
    p_gg: float | None
    n: int
    excluded: tuple[Exclusion, ...]
    testable: bool
    note: str = ""


@dataclass(frozen=True)
class AlphaResult:
    """Cronbach's alpha of one experiment's questionnaire answers."""

    alpha: float | None
    ci95: tuple[float, float] | None
    n: int
    items: int
    reliable: bool | None
    """``alpha`` at or above the reliability threshold (None when alpha is undefined)."""
    excluded: tuple[Exclusion, ...]
    testable: bool
    note: str = ""


@dataclass(frozen=True)
class LikertResult:
    """The questionnaire: reliability per experiment and effect sizes on the composite."""

    items: tuple[str, ...]
    synthetic: bool
    """Every answer comes from a simulated participant (a mix of kinds is not synthetic, and
    says so in the messages)."""
    threshold: float
    cronbach_alpha: Mapping[str, AlphaResult]
    composite_means: Mapping[str, float | None]
    cohen_d: Mapping[str, Mapping[str, float | None]]
    """``cohen_d[row][column]`` = row − column, paired on the composite."""
    cohen_d_n: Mapping[str, Mapping[str, int]]
    """Participants behind each d."""


@dataclass(frozen=True)
class StudyStats:
    """Every statistic of one study's analysis."""

    source: str
    settings: AnalysisConfig
    """As asked (``lh_steps`` may name steps the study lacks: see :attr:`lh_steps`)."""
    lh_steps: tuple[int, ...]
    """The LH steps analysed: those of ``settings.lh_steps`` the study has, in that order."""
    reference: str
    experiments: tuple[str, ...]
    participants: tuple[str, ...]
    results: Mapping[int, Mapping[str, MetricResult]]
    """LH step → metric → result."""
    interaction: Mapping[str, InteractionResult]
    """Metric → interaction test (empty with fewer than two analysed LH steps)."""
    likert: LikertResult | None
    """None without questionnaire answers."""
    messages: tuple[str, ...]
    """Who was left out of which test, what was not testable or skipped."""
    decision_times: tuple[DecisionTime, ...] = ()
    """Real participants' decision times per experiment (:mod:`~.timing`; empty without)."""
    workload: tuple[Workload, ...] = ()
    """Real participants' raw NASA-TLX per experiment (:mod:`~.workload`; empty without)."""
    order_effects: Mapping[int, Mapping[str, AnovaResult]] = field(default_factory=dict)
    """LH step → metric → the RM-ANOVA of the experiment's position in each participant's
    order (:mod:`~.order`; empty when every participant ran the same order)."""
