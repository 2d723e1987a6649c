"""The package's exception hierarchy: one base class, one subclass per kind of failure."""


class HmasError(Exception):
    """Base class of every error this package raises on purpose."""


class ScenarioError(HmasError, ValueError):
    """A scenario file (or an override) is missing, malformed or describes something impossible."""


class DesignError(ScenarioError):
    """The scenario's controller or cyber-layer design (regulator, LQR, gains, masks) has no finite
    solution; the message names the keys it was built from."""


class ModelError(HmasError):
    """An MJCF model lacks an element the testbed relies on, or has unusable parameters."""


class NonFiniteError(HmasError):
    """A non-finite number reached the solver's input or the physics state: the run stops there."""


class OutputError(HmasError):
    """A run's output folder cannot be created or written."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be (``hmas_mj.cli.main`` installs the handler): handled like Ctrl-C,
    reported as ``"stopped_by": "terminate"`` and exit status 143."""

    #: set by the command line's SIGTERM handler: where a stop is caught deep down (a pool, a render
    #: worker) and only "interrupted" comes back, the exit status still says which signal it was
    seen = False


def stop_status() -> int:
    """The exit status of a stopped command: 143 after a SIGTERM (``Terminated.seen``), 130 for Ctrl-C."""
    return 143 if Terminated.seen else 130
