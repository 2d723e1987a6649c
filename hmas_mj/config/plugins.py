"""Plug-ins: classes named in a scenario by their import path, ``package.module:Name``.

``controller.kind`` and the entries of ``privacy.attackers`` take a built-in name or such a path; the
module is imported from an installed package, ``PYTHONPATH`` or the current directory (as ``python -m``
would), and any failure is a :class:`~hmas_mj.errors.ScenarioError` naming the key.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

from hmas_mj.errors import ScenarioError


def is_import_path(name: str) -> bool:
    """Whether a scenario value names a plug-in (``package.module:Name``) rather than a built-in."""
    return ":" in name


def load_plugin(path: str, key: str, source: str) -> Any:
    """The object at ``package.module:Name``; a ScenarioError naming ``key`` if it cannot be imported."""
    module, _, name = path.partition(":")
    here = os.getcwd()
    # as `python -m` does: a plug-in beside the scenarios needs no install; the working directory is
    # searched (last) for this import only, and sys.path is left as it was
    added = here not in sys.path
    if added:
        sys.path.append(here)
    try:
        obj = getattr(importlib.import_module(module), name)
    except ImportError as e:
        raise ScenarioError(f"{source}: {key}: cannot import '{module}' ({e})") from None
    except AttributeError:
        raise ScenarioError(f"{source}: {key}: module '{module}' has no '{name}'") from None
    finally:
        if added and here in sys.path:
            sys.path.remove(here)
    if not callable(obj):
        raise ScenarioError(f"{source}: {key}: '{path}' is not a class or function")
    return obj
