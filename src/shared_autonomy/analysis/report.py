"""``report.html``: one self-contained page a researcher can open offline and send on.

Everything is inline: the style sheet, and every figure as a base64 ``data:`` URI; the page
loads no script and no external resource. Sections: study settings, notes (left-out
participants, untestable cells, skipped figures), hypotheses with what the data say, the
ANOVA and post-hoc tables per LH step (Tables 4/5), the interaction test, the paper's
figures beside ours, the reproduction of the paper (its 32 verdicts beside ours), the
questionnaire's reliability and effect sizes, and the figures.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from shared_autonomy import __version__
from shared_autonomy.analysis.data import StudyData
from shared_autonomy.analysis.hypotheses import HypothesisVerdict
from shared_autonomy.analysis.order import order_table
from shared_autonomy.analysis.reproduction import (
    Reproduction,
    ReproductionUnavailable,
    cell_table,
    hypothesis_table,
    summary_line,
)
from shared_autonomy.analysis.results import StudyStats
from shared_autonomy.analysis.stats_json import settings_entry
from shared_autonomy.analysis.tables import (
    PER_LENGTH_NOTE,
    alpha_table,
    anova_table,
    cohen_table,
    interaction_table,
    paper_step_label,
    per_length_metrics,
    posthoc_table,
    reference_table,
)
from shared_autonomy.analysis.timing import decision_table
from shared_autonomy.analysis.workload import workload_table

STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 70em; color: #222;
       padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: .92em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #555; font-size: .9em; }
.verdict { font-weight: 600; padding: .1em .5em; border-radius: .3em; }
.supported { background: #d9f2d9; } .partially-supported { background: #fdf1c7; }
.not-supported { background: #f8d4d4; } .not-testable { background: #e6e6e6; }
.note { color: #7a4a00; } nav a { margin-right: 1em; }
"""

CAPTIONS: dict[str, str] = {
    "satisfaction_by_lh_step.png": "User satisfaction (positive evaluations per autonomous "
    "action shown) against the LH step, mean and 95 % confidence band per experiment.",
    "override_rate_by_lh_step.png": "User overrides per autonomous action shown against the LH "
    "step.",
    "task_return_by_lh_step.png": "Task return against the LH step.",
    "episode_length_by_lh_step.png": "Episode length (actions to success) against the LH step.",
    "shft_step.png": "Figure 9: prior, likelihood and posterior over the actions L, R, F, B at "
    "the study's first short-horizon fine-tuning step.",
    "cohen_d.png": "Figure 10: Cohen's d on the Likert composite; red frame: the reference "
    "against every other experiment; blue frames: each experiment against its predecessor.",
    "likert_items.png": "Figure 11: answers to each questionnaire item per experiment.",
}
"""Caption of each figure file."""


def _table(frame: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row) + "</tr>"
        for row in frame.itertuples(index=False)
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _flatten(settings: Mapping[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    for key, value in settings.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            rows += _flatten(value, f"{name}.")
        elif isinstance(value, str | int | float | bool) or value is None:
            rows.append((name, str(value)))
        else:
            rows.append((name, json.dumps(value, default=str)))
    return rows


def _settings_section(data: StudyData, stats: StudyStats) -> str:
    counts = [
        ("source", data.source or "in-memory data"),
        ("participants", f"{len(data.participants)}: {', '.join(data.participants)}"),
        ("experiments", ", ".join(data.experiments)),
        ("reference experiment", data.reference),
        ("LH steps in the data", ", ".join(str(s) for s in data.lh_steps)),
        ("episodes", str(len(data.episodes))),
        ("questionnaire answers", str(len(data.questionnaire))),
        ("step records", "none" if data.steps is None else str(len(data.steps))),
    ]
    analysis = [(f"analysis.{k}", str(v)) for k, v in settings_entry(stats).items()]
    study = [(f"study.{k}", v) for k, v in _flatten(data.settings)]
    descriptions = [(f"experiment {k}", v) for k, v in data.descriptions.items()]
    frame = pd.DataFrame(counts + descriptions + study + analysis, columns=["setting", "value"])
    return f'<section id="settings"><h2>Study settings</h2>{_table(frame)}</section>'


def _notes_section(messages: Sequence[str]) -> str:
    if not messages:
        return (
            '<section id="notes"><h2>Notes</h2><p>Every participant had every cell; every '
            "test was testable.</p></section>"
        )
    items = "".join(f'<li class="note">{html.escape(m)}</li>' for m in messages)
    return f'<section id="notes"><h2>Notes</h2><ul>{items}</ul></section>'


def _hypotheses_section(hypotheses: Mapping[str, HypothesisVerdict]) -> str:
    parts = ['<section id="hypotheses"><h2>Hypotheses: what the data say</h2>']
    for name, entry in hypotheses.items():
        verdict = entry.verdict
        css = verdict.replace(" ", "-")
        evidence = "".join(f"<li>{html.escape(e)}</li>" for e in entry.evidence)
        parts.append(
            f'<h3>{html.escape(name)} <span class="verdict {css}">{html.escape(verdict)}'
            f"</span></h3><p><em>{html.escape(entry.statement)}</em></p><ul>{evidence}</ul>"
        )
    parts.append(
        "<p>Verdicts are computed from the tests above (significance after Holm correction at "
        "the chosen alpha); the rules are in <code>shared_autonomy.analysis.hypotheses</code>."
        "</p></section>"
    )
    return "".join(parts)


def _objective_section(stats: StudyStats) -> str:
    parts = ['<section id="objective"><h2>Objective metrics (paper §7.2)</h2>']
    for step in stats.results:
        label = {"first": " — paper Table 4", "last": " — paper Table 5"}.get(
            paper_step_label(stats, step) or "", ""
        )
        parts.append(
            f"<h3>LH step {step}{label}</h3><p>Repeated-measures ANOVA across experiments "
            f"(p (GG): Greenhouse–Geisser corrected):</p>{_table(anova_table(stats, step))}"
            "<p>Post-hoc paired t-tests, Holm-corrected: p-value (mean of the first, mean of "
            "the second); NS: not significant; -: ANOVA not significant, no post-hoc test.</p>"
            f"{_table(posthoc_table(stats, step))}"
        )
    per_length = per_length_metrics(stats)
    if per_length:
        parts.append(
            f"<h3>The paper's literal rates, per episode length</h3><p>{PER_LENGTH_NOTE}</p>"
        )
        for step in stats.results:
            parts.append(
                f"<p>LH step {step}:</p>{_table(anova_table(stats, step, per_length))}"
                f"{_table(posthoc_table(stats, step, per_length))}"
            )
    if stats.interaction:
        parts.append(
            "<h3>Experiment × LH step interaction</h3><p>Two-way repeated-measures ANOVA over "
            "the analysed LH steps: does the metric move differently between them per "
            f"experiment?</p>{_table(interaction_table(stats))}"
        )
    parts.append("</section>")
    return "".join(parts)


def _reference_section(stats: StudyStats) -> str:
    frame = reference_table(stats)
    if frame.empty:
        body = (
            "<p>The paper's figures refer to experiments EXP-1..EXP-5 at LH steps 1 and 9; "
            "this study's experiments or LH steps do not match, so there is nothing to set "
            "beside them.</p>"
        )
    else:
        body = (
            "<p>The paper's means come from real participants on a Kinova Jaco-2 (Tables 4 "
            "and 5, significant cells only; §7.2 ANOVA p-values); they are for comparison, "
            f"not a target.</p>{_table(frame)}"
        )
    return f'<section id="reference"><h2>The paper\'s figures beside ours</h2>{body}</section>'


def _reproduction_section(result: Reproduction | ReproductionUnavailable | None) -> str:
    if result is None:
        return ""
    head = '<section id="reproduction"><h2>Reproduction of the paper</h2>'
    if isinstance(result, ReproductionUnavailable):
        return f"{head}<p>Not available: {html.escape(result.reason)}.</p></section>"
    notes = "".join(f'<p class="note">Note: {html.escape(n)}.</p>' for n in result.notes)
    return (
        f"{head}<p><strong>{html.escape(summary_line(result))}</strong> Our verdict is S only "
        "where the ANOVA at that LH step is significant and the Holm-corrected post-hoc test "
        "is too, with EXP-5 better; a significant difference with EXP-5 worse is shown as "
        f"such and counts as not significant.</p>{notes}{_table(cell_table(result))}"
        "<h3>Hypotheses by the paper's own criteria</h3><p>How §7.2 reads Tables 4 and 5 "
        "into its conclusions, applied to our verdicts (the rules are in "
        "<code>shared_autonomy.analysis.reproduction</code>; the verdicts above use ours).</p>"
        f"{_table(hypothesis_table(result))}</section>"
    )


def _subjective_section(stats: StudyStats) -> str:
    likert = stats.likert
    if likert is None:
        body = "<p>No questionnaire answers were given.</p>"
    else:
        marker = (
            "<p><strong>These answers are synthetic</strong> (simulated participants).</p>"
            if likert.synthetic
            else ""
        )
        body = (
            f"{marker}<p>Cronbach's alpha per experiment; a composite score is justified at "
            f"alpha ≥ {likert.threshold} (paper §6.3).</p>{_table(alpha_table(stats))}"
            "<p>Cohen's d on the Likert composite (row − column; 0.2 small, 0.5 medium, "
            f"0.8 large):</p>{_table(cohen_table(stats))}"
        )
    return f'<section id="subjective"><h2>Questionnaire (paper §7.3)</h2>{body}</section>'


def _decision_section(stats: StudyStats) -> str:
    if not stats.decision_times:
        body = "<p>No decision times: the participants were simulated.</p>"
    else:
        body = (
            "<p>How long the real participants took from a prompt shown to its answer, s "
            "(<code>plan_median_s</code>: at the start of a plan).</p>"
            + _table(decision_table(stats.decision_times))
        )
    return f'<section id="decisions"><h2>Decision times</h2>{body}</section>'


def _workload_section(data: StudyData, stats: StudyStats) -> str:
    parts = []
    if stats.workload:
        parts.append(
            "<p>Raw NASA-TLX per experiment, 0 very low .. 100 very high (performance: 0 "
            "perfect, 100 failure).</p>" + _table(workload_table(stats.workload))
        )
    comments = data.comments
    if comments is not None:
        said = comments[comments["text"].astype(str).str.strip() != ""]
        for experiment in [e for e in data.experiments if e in set(said["experiment"])]:
            rows = said[said["experiment"] == experiment]
            items = "".join(
                f"<li><strong>{html.escape(str(r.participant))}</strong>: "
                f"{html.escape(str(r.text))}</li>"
                for r in rows.itertuples(index=False)
            )
            parts.append(f"<h3>Comments on {html.escape(experiment)}</h3><ul>{items}</ul>")
    if not parts:
        parts.append("<p>No workload ratings or comments were asked or given.</p>")
    return f'<section id="workload"><h2>Workload and comments</h2>{"".join(parts)}</section>'


def _order_section(stats: StudyStats) -> str:
    if not stats.order_effects:
        body = (
            "<p>Every participant ran the experiments in the same order: no order effect to "
            "test.</p>"
        )
    else:
        body = (
            "<p>The participants ran the experiments in different orders: repeated-measures "
            "ANOVA with the experiment's position in each participant's order as the factor "
            "(a position effect is learning or fatigue).</p>"
            + _table(order_table(stats.order_effects))
        )
    return f'<section id="order"><h2>Order effects</h2>{body}</section>'


def _figures_section(figures: Sequence[Path]) -> str:
    parts = ['<section id="figures"><h2>Figures</h2>']
    for path in figures:
        encoded = base64.b64encode(path.read_bytes()).decode("ascii")
        caption = html.escape(CAPTIONS.get(path.name, path.name))
        parts.append(
            f'<figure><img src="data:image/png;base64,{encoded}" alt="{caption}" '
            f'data-file="{html.escape(path.name)}"><figcaption>{caption}</figcaption></figure>'
        )
    parts.append("</section>")
    return "".join(parts)


def render_report(
    data: StudyData,
    stats: StudyStats,
    hypotheses: Mapping[str, HypothesisVerdict],
    figures: Sequence[Path],
    reproduction: Reproduction | ReproductionUnavailable | None = None,
) -> str:
    """The whole page as one HTML string (with the reproduction section when given)."""
    nav = "".join(
        f'<a href="#{anchor}">{title}</a>'
        for anchor, title in (
            ("settings", "Settings"),
            ("notes", "Notes"),
            ("hypotheses", "Hypotheses"),
            ("objective", "Objective metrics"),
            ("reference", "Paper vs ours"),
            ("reproduction", "Reproduction"),
            ("subjective", "Questionnaire"),
            ("decisions", "Decision times"),
            ("workload", "Workload"),
            ("order", "Order effects"),
            ("figures", "Figures"),
        )
    )
    sections = [
        _settings_section(data, stats),
        _notes_section(stats.messages),
        _hypotheses_section(hypotheses),
        _objective_section(stats),
        _reference_section(stats),
        _reproduction_section(reproduction),
        _subjective_section(stats),
        _decision_section(stats),
        _workload_section(data, stats),
        _order_section(stats),
        _figures_section(figures),
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>Shared-autonomy study analysis</title><style>{STYLE}</style></head><body>"
        "<h1>Shared-autonomy study analysis</h1>"
        f"<p>Statistics of Yousefi, Chen &amp; Sharf (IJRR 2025) §6.3 and §7 on "
        f"{html.escape(data.source or 'in-memory data')}; made by shared-autonomy "
        f"{html.escape(__version__)}.</p><nav>{nav}</nav>{''.join(sections)}</body></html>\n"
    )


def write_report(
    data: StudyData,
    stats: StudyStats,
    hypotheses: Mapping[str, HypothesisVerdict],
    figures: Sequence[Path],
    out_dir: Path,
    reproduction: Reproduction | ReproductionUnavailable | None = None,
) -> Path:
    """Write ``report.html`` into ``out_dir`` and return its path."""
    path = out_dir / "report.html"
    page = render_report(data, stats, hypotheses, figures, reproduction)
    path.write_text(page, encoding="utf-8")
    return path
