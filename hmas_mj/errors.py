"""The package's exception hierarchy: one base class, one subclass per kind of failure."""


class HmasError(Exception):
    """Base class of every error this package raises on purpose."""


class ScenarioError(HmasError, ValueError):
    """A scenario file (or an override) is missing, malformed or describes something impossible."""


class ModelError(HmasError):
    """An MJCF model lacks an element the testbed relies on, or has unusable parameters."""
