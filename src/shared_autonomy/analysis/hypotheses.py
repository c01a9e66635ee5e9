"""What the statistics say about the paper's hypotheses H1a, H1b and H2 (§6.5).

Each verdict is derived from the computed tests, never from the paper's conclusions:

- **H1a** (SHFT helps early): at the first analysed LH step, the reference (EXP-5) is
  *supported* when it is significantly better than every other experiment on at least one
  metric and significantly worse on none; *partially supported* when it is significantly
  better than some; *not supported* otherwise.
- **H1b** (SHFT does not degrade LHFT): at the last analysed LH step, *supported* when the
  reference is significantly worse than no experiment on any metric; *partially supported*
  when it is worse on some comparisons and better on others; *not supported* when it is
  only ever worse.
- **H2** (the channels shape LHFT): *supported* when the experiments differ significantly at
  the last LH step (ANOVA and a post-hoc pair) or the experiment × LH-step interaction is
  significant for some metric; *not supported* when some such test is testable and none is
  significant; *not testable* when none is testable.

A metric whose reference has no values at the LH step (an interrupted study's, or a
``--reference`` without episodes there) tests nothing about the reference: with no such
metric left, H1a and H1b are *not testable*.

The Likert composite's Cohen's d (reference vs each, and each vs its predecessor) is added as
subjective evidence, with the paper's size names (0.2 small, 0.5 medium, 0.8 large).

>>> effect_size_name(0.66), effect_size_name(-1.2), effect_size_name(0.1)
('medium', 'large', 'negligible')
"""

from __future__ import annotations

from dataclasses import dataclass

from shared_autonomy.analysis.formatting import format_mean, p_text
from shared_autonomy.analysis.metrics import HIGHER_IS_BETTER, METRIC_LABELS, METRICS
from shared_autonomy.analysis.results import StudyStats

STATEMENTS: dict[str, str] = {
    "H1a": (
        "In the early long-horizon step (LH step 1), short-horizon fine-tuning (EXP-5) is "
        "beneficial over its counterpart without it (EXP-4) and over every other channel "
        "combination (EXP-1..3)."
    ),
    "H1b": "The use of short-horizon fine-tuning does not degrade long-horizon fine-tuning.",
    "H2": (
        "Long-horizon policy fine-tuning depends on the interaction channels (satisfaction "
        "feedback, override with and without a direct action, direct actions by design)."
    ),
}
"""The hypotheses in the paper's words (§6.5), shortened."""


@dataclass(frozen=True)
class HypothesisVerdict:
    """What the computed tests say about one hypothesis."""

    statement: str
    """The hypothesis in the paper's words (:data:`STATEMENTS`)."""
    verdict: str
    """``supported``, ``partially supported``, ``not supported`` or ``not testable``."""
    lh_step: int | None
    """The LH step the verdict is judged at (None when nothing could be judged)."""
    evidence: tuple[str, ...]
    """Sentences naming the tests behind the verdict."""


def effect_size_name(d: float) -> str:
    """Cohen's name for the size of ``d`` (paper §7.3 thresholds 0.2, 0.5, 0.8)."""
    size = abs(d)
    if size >= 0.8:
        return "large"
    if size >= 0.5:
        return "medium"
    return "small" if size >= 0.2 else "negligible"


def _comparisons(
    stats: StudyStats, step: int
) -> tuple[dict[str, list[str]], list[str], list[str], int]:
    """At one LH step: experiments the reference beats (metric list), losses, notes, #tested."""
    reference = stats.reference
    better: dict[str, list[str]] = {}
    worse: list[str] = []
    notes: list[str] = []
    tested = 0
    for metric in METRICS:
        entry = stats.results[step][metric]
        label = METRIC_LABELS[metric]
        if reference not in entry.experiments:
            notes.append(f"{label}: {reference} has no values at LH step {step}.")
            continue
        if not entry.anova.testable:
            notes.append(f"{label}: not testable ({entry.anova.note}).")
            continue
        tested += 1
        if not entry.significant:
            notes.append(
                f"{label}: the experiments do not differ significantly "
                f"(ANOVA {p_text(entry.anova.p)})."
            )
            continue
        wins, losses = [], []
        for test in entry.posthoc.values():
            if reference not in (test.a, test.b) or not test.significant:
                continue
            other = test.other(reference)
            ours, theirs = test.mean_of(reference), test.mean_of(other)
            good = (ours > theirs) == HIGHER_IS_BETTER[metric]
            text = (
                f"{other} ({format_mean(theirs, metric)} vs {format_mean(ours, metric)} for "
                f"{reference}, {p_text(test.p_holm, 'p_holm')})"
            )
            if good:
                better.setdefault(other, []).append(label)
                wins.append(text)
            else:
                worse.append(f"{label}: {text}")
                losses.append(text)
        summary = f"{label} (ANOVA {p_text(entry.anova.p)}): "
        summary += f"{reference} significantly better than {', '.join(wins)}" if wins else ""
        summary += "; " if wins and losses else ""
        summary += f"significantly worse than {', '.join(losses)}" if losses else ""
        if not wins and not losses:
            summary += f"no pair with {reference} significant after Holm correction"
        notes.append(summary + ".")
    return better, worse, notes, tested


def _likert_evidence(stats: StudyStats, consecutive: bool) -> list[str]:
    likert = stats.likert
    if likert is None:
        return []
    matrix = likert.cohen_d
    reference = stats.reference
    names = [e for e in stats.experiments if e in matrix]
    pairs = (
        list(zip(names[1:], names[:-1], strict=False))
        if consecutive
        else [(reference, e) for e in names if e != reference and reference in matrix]
    )
    sizes = [(a, b, matrix[a][b]) for a, b in pairs]
    parts = [
        f"{a} vs {b} d = {d:.2f} ({effect_size_name(d)})" for a, b, d in sizes if d is not None
    ]
    if not parts:
        return []
    kind = " (synthetic answers)" if likert.synthetic else ""
    return [f"Likert composite{kind}, Cohen's d: " + "; ".join(parts) + "."]


def _verdict(name: str, verdict: str, step: int | None, evidence: list[str]) -> HypothesisVerdict:
    return HypothesisVerdict(STATEMENTS[name], verdict, step, tuple(evidence))


def h1a(stats: StudyStats) -> HypothesisVerdict:
    """H1a at the first analysed LH step."""
    steps = list(stats.results)
    if not steps:
        return _verdict("H1a", "not testable", None, ["No LH step was analysed."])
    step = steps[0]
    reference = stats.reference
    others = [e for e in stats.experiments if e != reference]
    better, worse, notes, tested = _comparisons(stats, step)
    if tested == 0:
        verdict = "not testable"
    elif set(others) <= set(better) and not worse:
        verdict = "supported"
    elif better:
        verdict = "partially supported"
    else:
        verdict = "not supported"
    beaten = ", ".join(f"{e} ({'; '.join(better[e])})" for e in others if e in better)
    lead = (
        f"At LH step {step}, {reference} is significantly better than {beaten}."
        if better
        else f"At LH step {step}, {reference} is significantly better than no other experiment."
    )
    return _verdict("H1a", verdict, step, [lead, *notes, *_likert_evidence(stats, False)])


def h1b(stats: StudyStats) -> HypothesisVerdict:
    """H1b at the last analysed LH step (needs two analysed LH steps)."""
    steps = list(stats.results)
    if len(steps) < 2:
        return _verdict(
            "H1b", "not testable", None, ["Needs a later LH step besides the first one."]
        )
    step = steps[-1]
    reference = stats.reference
    better, worse, notes, tested = _comparisons(stats, step)
    if tested == 0:
        verdict = "not testable"
    elif not worse:
        verdict = "supported"
    elif better:
        verdict = "partially supported"
    else:
        verdict = "not supported"
    lead = (
        f"At LH step {step}, {reference} is significantly worse than: {'; '.join(worse)}."
        if worse
        else f"At LH step {step}, {reference} is significantly worse than no experiment on any "
        "metric."
    )
    drift = []
    first = stats.results[steps[0]]
    for metric in METRICS:
        a = first[metric].means.get(reference)
        b = stats.results[step][metric].means.get(reference)
        if a is not None and b is not None:
            drift.append(
                f"{METRIC_LABELS[metric]} {format_mean(a, metric)} → {format_mean(b, metric)}"
            )
    if drift:
        notes.append(f"{reference} from LH step {steps[0]} to {step}: " + ", ".join(drift) + ".")
    return _verdict("H1b", verdict, step, [lead, *notes])


def h2(stats: StudyStats) -> HypothesisVerdict:
    """H2 from the last LH step's differences and the experiment × LH-step interaction."""
    steps = list(stats.results)
    if not steps:
        return _verdict("H2", "not testable", None, ["No LH step was analysed."])
    step = steps[-1]
    alpha = stats.settings.alpha
    evidence, found, testable, anova_only = [], False, False, []
    for metric in METRICS:
        entry = stats.results[step][metric]
        label = METRIC_LABELS[metric]
        if entry.anova.testable:
            testable = True
        pairs = [k for k, t in entry.posthoc.items() if t.significant]
        if entry.significant and pairs:
            found = True
            evidence.append(
                f"LH step {step}, {label}: the experiments differ (ANOVA "
                f"{p_text(entry.anova.p)}); significant pairs: {', '.join(pairs)}."
            )
        elif entry.significant:
            anova_only.append(label)
            evidence.append(
                f"LH step {step}, {label}: the ANOVA differs ({p_text(entry.anova.p)}), but no "
                "pair of experiments is significant after Holm correction."
            )
        interaction = stats.interaction.get(metric)
        if interaction and interaction.testable:
            testable = True
            p = interaction.p_gg if stats.settings.anova_gate == "p_gg" else interaction.p
            if p is not None and p < alpha:
                found = True
                evidence.append(
                    f"{label}: experiment × LH step interaction F({interaction.df1}, "
                    f"{interaction.df2}) = {interaction.F:.2f}, {p_text(p)}: the "
                    "experiments change this metric differently over fine-tuning."
                )
    if not found:
        differs = (
            f"No pair of experiments differs significantly on any metric at LH step {step}"
            if anova_only
            else f"No metric differs between the experiments at LH step {step}"
        )
        evidence.append(
            differs
            + (
                ", and no experiment × LH step interaction is significant."
                if stats.interaction
                else "."
            )
        )
    verdict = "supported" if found else "not supported" if testable else "not testable"
    return _verdict("H2", verdict, step, [*evidence, *_likert_evidence(stats, True)])


def assess(stats: StudyStats) -> dict[str, HypothesisVerdict]:
    """The three verdicts with their evidence, keyed ``H1a``, ``H1b``, ``H2``."""
    return {"H1a": h1a(stats), "H1b": h1b(stats), "H2": h2(stats)}
