"""Diagnose missing physics: locate the mismatch, name the effect, refit, decide.

``diagnose(io.read_case(folder))`` identifies the paper's model from all recordings of a
case (:func:`idm_jax.identify`),
says where the residual lives (:mod:`._locate`), ranks the effects of
:mod:`idm_jax.effects` by a score test and refits the best (:mod:`._name`,
:mod:`._refit`), and decides by BIC, practical significance, held-out error and the noise
floor (:mod:`._rule`, :mod:`._core`). The result's ``report()`` is the diagnosis report
of docs/data-formats.md.
"""

from ._core import (
    DBIC_MIN as DBIC_MIN,
    EXPLAIN_MIN as EXPLAIN_MIN,
    EXPLAIN_TOTAL_MIN as EXPLAIN_TOTAL_MIN,
    LOO_MAX as LOO_MAX,
    PRACTICAL_MIN as PRACTICAL_MIN,
    PRACTICAL_NEXT as PRACTICAL_NEXT,
    RHO_OK as RHO_OK,
    Diagnosis as Diagnosis,
    Step as Step,
    diagnose as diagnose,
)
from ._locate import (
    Location as Location,
    drive_labels as drive_labels,
    locate as locate,
    motion_labels as motion_labels,
    noise_floor as noise_floor,
)
from ._name import (
    ProbeColumns as ProbeColumns,
    Score as Score,
    bic as bic,
    loo_ssr as loo_ssr,
    predict as predict,
    probe_columns as probe_columns,
    score_tests as score_tests,
)
from ._report import (
    PLOT_FILES as PLOT_FILES,
    make_report as make_report,
    plot as plot,
    verdict as verdict,
)

REPORT_KEYS = ("baseline", "located", "detected", "unmodelled", "final")
