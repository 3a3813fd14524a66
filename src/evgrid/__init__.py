"""evgrid: evidential occupancy grids and dynamic object detection from conflict pairs.

The method is Hadj Henni, Soriano, Lopez, Ramdani, "Improved dynamic object detection within
evidential grids framework", IEEE CASE 2019, read as ``paper/READING.md`` fixes.
"""

from evgrid.belief import (
    BINARY,
    Frame,
    combine_conjunctive,
    combine_dempster,
    conflict_pair,
    difbetp,
    discount,
    pignistic,
    vacuous,
    validate_masses,
)
from evgrid.detector import DetectorParams, DynamicGridDetector, StepResult, algorithm1
from evgrid.errors import (
    EvgridError,
    GeometryError,
    InputFormatError,
    MassError,
    OutputError,
    ParameterError,
)
from evgrid.thresholds import Thresholds, derive_thresholds, paper_thresholds

__version__ = "0.1.0"

__all__ = [
    "BINARY",
    "DetectorParams",
    "DynamicGridDetector",
    "EvgridError",
    "Frame",
    "GeometryError",
    "InputFormatError",
    "MassError",
    "OutputError",
    "ParameterError",
    "StepResult",
    "Thresholds",
    "__version__",
    "algorithm1",
    "combine_conjunctive",
    "combine_dempster",
    "conflict_pair",
    "derive_thresholds",
    "difbetp",
    "discount",
    "paper_thresholds",
    "pignistic",
    "vacuous",
    "validate_masses",
]
