"""Demonstrations: the :class:`DemonstrationSet` format, validation and the reference importer."""

from torchrl_flair.data.demonstrations import (
    FORMAT_NAME,
    FORMAT_VERSION,
    DemonstrationSet,
    record_demonstration,
)
from torchrl_flair.data.reference_pickle import import_reference_pickle
from torchrl_flair.data.validation import DemonstrationFormatError, validate_demonstration

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "DemonstrationFormatError",
    "DemonstrationSet",
    "import_reference_pickle",
    "record_demonstration",
    "validate_demonstration",
]
