"""How the analysis prints numbers: p-values and means with the paper's precision, Markdown.

>>> format_p(0.0004), format_p(0.0123), format_p(None)
('< 0.001', '0.012', 'n/a')
>>> print(markdown(pd.DataFrame({"metric": ["a"], "p": ["< 0.001"]})))
| metric | p |
| --- | --- |
| a | < 0.001 |
"""

from __future__ import annotations

import math

import pandas as pd


def format_p(p: float | None) -> str:
    """A p-value as the paper prints it."""
    if p is None or not math.isfinite(p):
        return "n/a"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def p_text(p: float | None, name: str = "p") -> str:
    """A p-value in running text: ``p < 0.001`` or ``p = 0.028``.

    >>> p_text(0.0001), p_text(0.0284, "p_holm")
    ('p < 0.001', 'p_holm = 0.028')
    """
    text = format_p(p)
    return f"{name} {text}" if text.startswith("<") else f"{name} = {text}"


def format_mean(value: float | None, metric: str) -> str:
    """A metric mean with the paper's precision (episode length 1 decimal, rates 3)."""
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.1f}" if metric == "episode_length" else f"{value:.3f}"


def format_number(value: float | None, digits: int = 3) -> str:
    """A float with ``digits`` decimals, ``n/a`` when missing."""
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}"


def markdown(frame: pd.DataFrame) -> str:
    """A DataFrame (its columns, not its index) as a GitHub Markdown table."""

    def cell(value: object) -> str:
        return str(value).replace("|", "\\|").replace("\n", " ")

    lines = [
        "| " + " | ".join(cell(c) for c in frame.columns) + " |",
        "| " + " | ".join("---" for _ in frame.columns) + " |",
    ]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(False)]
    return "\n".join(lines)
