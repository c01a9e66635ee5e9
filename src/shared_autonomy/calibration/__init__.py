"""Calibration of the simulated participants (``shared-autonomy calibrate``).

Two ways to a ``[population]`` section for a study file
(:class:`~shared_autonomy.operators.PopulationConfig`):

- **From target figures** (:mod:`.targets`): search one population parameter per target
  metric (its lever) with Nelder–Mead on simulated studies until their figures match, e.g. the
  paper's EXP-1 at LH step 1 — satisfaction 0.423, override rate 0.073 — which identify the
  share of slew-first people ``arc_first_share`` and the centre of ``override_propensity``.
  The file's header holds the targets, the fitted values, the residuals (simulated − target)
  and the command that made it.
- **From a study database of real people** (:mod:`.records`, :mod:`.likelihood`,
  :mod:`.people`): fit every ``human`` participant recorded by ``shared-autonomy serve`` by
  maximum likelihood under the simulated operator's model, then write the population drawn
  around them, with a comment per person — so a lab can simulate its own people after a pilot.

**The shipped default population** (``arc_first_share`` and the ``override_propensity`` range of
:class:`~shared_autonomy.operators.PopulationConfig`) is the output of calibrating on the
paper's EXP-1 at LH step 1 alone, with the shipped base policy and learning settings::

    shared-autonomy calibrate --out population.toml --workers 2

(the defaults spelled out: ``--target EXP-1:satisfaction=0.423 --target
EXP-1:override_rate=0.073 --lh-step 1 --participants 30 --seeds 0,1,2 --maxfev 40``). The file's
header ends with the two lines to paste into ``PopulationConfig``. Rerun it whenever the base
policy, the learning or the operator model changes; nothing is fitted to the other
experiments or to LH step 9, which stay the held-out check of the model.
"""

from shared_autonomy.calibration.fragment import (
    people_header,
    population_section,
    python_defaults,
    targets_header,
    write_fragment,
)
from shared_autonomy.calibration.likelihood import FittedPerson, fit_person
from shared_autonomy.calibration.people import (
    PeopleFit,
    PersonAnswers,
    calibrate_from_db,
    population_around,
    read_people,
)
from shared_autonomy.calibration.records import (
    DirectWindow,
    EpisodeAnswers,
    ProposalAnswer,
    StepRecord,
    episode_answers,
    records_of,
)
from shared_autonomy.calibration.targets import (
    LEVERS,
    METRICS,
    PAPER_EXP1,
    Evaluation,
    SearchConfig,
    SearchResult,
    Target,
    calibrate_to_targets,
    parse_target,
)

__all__ = [
    "LEVERS",
    "METRICS",
    "PAPER_EXP1",
    "DirectWindow",
    "EpisodeAnswers",
    "Evaluation",
    "FittedPerson",
    "PeopleFit",
    "PersonAnswers",
    "ProposalAnswer",
    "SearchConfig",
    "SearchResult",
    "StepRecord",
    "Target",
    "calibrate_from_db",
    "calibrate_to_targets",
    "episode_answers",
    "fit_person",
    "parse_target",
    "people_header",
    "population_around",
    "population_section",
    "python_defaults",
    "read_people",
    "records_of",
    "targets_header",
    "write_fragment",
]
