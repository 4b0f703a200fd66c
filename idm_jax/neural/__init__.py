"""Physics outside the effects library: learn the missing term, describe it.

When :func:`idm_jax.diagnose.diagnose` finds a residual that no effect of the library
explains (``unmodelled: true``), :func:`close_gap` fits a small equinox MLP as an extra
term of the vector field (a universal differential equation) at the placement the
evidence prefers — a force on the main body, on the weight, an extra PE stroke, or a
sensor correction — jointly with the paper's parameters, validates it on a held-out
recording, and describes what it learned (which inputs it follows, periodicity,
amplitude, a sparse symbolic formula) as the report's ``learned`` section.
Real fixed-body records go through :func:`close_gap_rig` (the rig is quasi-static
at their 1 Hz drive).
"""

from ._concealed import (
    UNMODELLED as UNMODELLED,
    D33Drift as D33Drift,
    MountBacklash as MountBacklash,
    make_unmodelled_case as make_unmodelled_case,
    unmodelled_plan as unmodelled_plan,
)
from ._describe import (
    analyse as analyse,
    describe as describe,
    sensitivity as sensitivity,
    spectrum as spectrum,
    stlsq as stlsq,
)
from ._fit import (
    JOINT_FREE as JOINT_FREE,
    GapFit as GapFit,
    NeuralError as NeuralError,
    NeuralFit as NeuralFit,
    fit_gap as fit_gap,
)
from ._gap import (
    close_gap as close_gap,
    close_gap_any as close_gap_any,
    report_section as report_section,
    split_heldout as split_heldout,
    verdict_line as verdict_line,
)
from ._library import (
    LIBRARY_TOP as LIBRARY_TOP,
    library_scan as library_scan,
)
from ._rig import close_gap_rig as close_gap_rig, fit_rig as fit_rig
from ._symbolic import (
    SYMBOLIC_CLASSES as SYMBOLIC_CLASSES,
    library_columns as library_columns,
    make_symbolic_term as make_symbolic_term,
    refit_symbolic as refit_symbolic,
)
from ._term import (
    PLACEMENTS as PLACEMENTS,
    AbstractNeuralTerm as AbstractNeuralTerm,
    NeuralMainForce as NeuralMainForce,
    NeuralMeasurement as NeuralMeasurement,
    NeuralStroke as NeuralStroke,
    NeuralWeightForce as NeuralWeightForce,
    make_term as make_term,
)
