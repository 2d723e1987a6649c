"""The ``hmas-mj`` command line (:func:`main`)."""

from hmas_mj.cli.main import main

__all__ = ["main"]
