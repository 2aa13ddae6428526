"""shapeuq: a benchmark suite for uncertainty quantification in cardiac shape reconstruction.

The repository root is the package: ``shapeuq.datasets`` is ``datasets/``, and so on.
Data flows ``datasets -> methods -> metrics -> runners (store) -> publisher``, and the
``experiments`` sit on top, saying which metrics each runs and how the publisher shows it;
``core`` holds the few types and the registry that every layer shares and imports nothing else.
"""

__version__ = "0.1.0"
