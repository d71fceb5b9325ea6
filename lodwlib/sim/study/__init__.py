"""The reproduction study: issue 12's realistic flight (px4 plant) and the paper's Section V (idealised references).

Not imported by ``lodwlib`` or ``lodwlib.sim``: ``import lodwlib.sim.study``.  Three steps, each a
function over plain data (``scripts/reproduce_paper.py`` is a thin command line over them)::

    from lodwlib.sim.study import StudyConfig, draw_figures, run_study, write_results

    R = run_study(StudyConfig.preset("quick"))            # runs the trials; JSON-serialisable dict
    R["figures"] = {k: os.path.relpath(p, out) for k, p in draw_figures(R, f"{out}/figures").items()}
    write_results(R, out)                                 # results.json and results.md

:mod:`~lodwlib.sim.study.runner` runs the trial sets through :func:`lodwlib.sim.run_trials`
(:mod:`~lodwlib.sim.study.px4`: paired comparisons with their Holm-corrected test family, and the
envelope maps; ``scripts/px4_study.py`` and ``scripts/envelope.py`` call them too),
:mod:`~lodwlib.sim.study.figures` draws (matplotlib, imported when drawing) and
:mod:`~lodwlib.sim.study.report` writes the text.  Progress goes to the ``lodwlib.sim.study`` logger.
"""

from __future__ import annotations

from .figures import draw_envelope, draw_figures
from .px4 import (
    MARGIN,
    PX4_METHODS,
    PX4_TESTS,
    holm_across,
    holm_family,
    run_comparison,
    run_envelope,
    run_methods,
    seed_kind,
    thrust_never_hurts,
)
from .report import evaluate_goals, read_results, refresh_goals, render_markdown, tables_text, write_results
from .runner import (
    ABLATIONS,
    HEADINGS,
    MAP_METHODS,
    PAIRS,
    PLANT_VARIANTS,
    PRESETS,
    PX4_BLOCKS,
    StudyConfig,
    cochran_q,
    heading_check,
    run_diagnostics,
    run_px4,
    run_study,
    wilson_consistent,
)

__all__ = [
    "ABLATIONS",
    "HEADINGS",
    "MAP_METHODS",
    "MARGIN",
    "PAIRS",
    "PLANT_VARIANTS",
    "PRESETS",
    "PX4_BLOCKS",
    "PX4_METHODS",
    "PX4_TESTS",
    "StudyConfig",
    "cochran_q",
    "draw_envelope",
    "draw_figures",
    "evaluate_goals",
    "heading_check",
    "holm_across",
    "holm_family",
    "read_results",
    "refresh_goals",
    "render_markdown",
    "run_comparison",
    "run_diagnostics",
    "run_envelope",
    "run_methods",
    "run_px4",
    "run_study",
    "seed_kind",
    "tables_text",
    "thrust_never_hurts",
    "wilson_consistent",
    "write_results",
]
