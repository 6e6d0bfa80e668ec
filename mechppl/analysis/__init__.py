"""Chapter 4 analysis: Occam's razor, projection, model quality, bimodality, diagnostics.

See ``docs/analysis.md`` for the decisions and ``examples/chapter4.ipynb`` for a walk-through.
"""

from mechppl.analysis.bimodality import HingePosterior, hinge_example
from mechppl.analysis.diagnostics import (
    TypeDiagnostics,
    format_decomposition,
    occam_decomposition,
)
from mechppl.analysis.figures import hinge_figure
from mechppl.analysis.model_quality import (
    ModelCheck,
    TangentStudy,
    bias_sweep,
    filter_predictive_check,
    predictive_check,
    tangent_study,
)
from mechppl.analysis.occam import occam_example, occam_models, occam_ratios
from mechppl.analysis.projection import projection_example, projection_models, projection_ratios
from mechppl.analysis.static import (
    Comparison,
    Disc,
    Gaussian,
    MCEstimate,
    StaticModel,
    circle_rectangle_area,
    compare,
    log_marginal_likelihood,
    monte_carlo_evidence,
    static_program,
)

__all__ = [
    "HingePosterior",
    "hinge_example",
    "hinge_figure",
    "TypeDiagnostics",
    "format_decomposition",
    "occam_decomposition",
    "ModelCheck",
    "TangentStudy",
    "bias_sweep",
    "filter_predictive_check",
    "predictive_check",
    "tangent_study",
    "occam_example",
    "occam_models",
    "occam_ratios",
    "projection_example",
    "projection_models",
    "projection_ratios",
    "Comparison",
    "Disc",
    "Gaussian",
    "MCEstimate",
    "StaticModel",
    "circle_rectangle_area",
    "compare",
    "log_marginal_likelihood",
    "monte_carlo_evidence",
    "static_program",
]
