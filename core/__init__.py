"""Types and registries shared by every layer (imports nothing else from shapeuq)."""

from shapeuq.core.types import (  # noqa: F401
    SURFACES,
    Context,
    Method,
    MethodUnavailable,
    Observation,
    ObservationError,
    Predictive,
    Reconstruction,
    surface_index,
)
