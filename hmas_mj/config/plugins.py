"""Plug-ins: classes named in a scenario by their import path, ``package.module:Name``.

``controller.kind`` and the entries of ``privacy.attackers`` take a built-in name or such a path; the
module is imported from an installed package, ``PYTHONPATH`` or the current directory (as ``python -m``
would), and any failure is a :class:`~hmas_mj.errors.ScenarioError` naming the key. A plug-in takes
parameters of its own from its scenario (``[controller.params]``, ``[privacy.scheme_params]``,
``[privacy.attacker_params.Name]``) by declaring a ``Params`` dataclass (:func:`plugin_params`).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import sys
from collections.abc import Mapping
from typing import Any

from hmas_mj.config.checks import boolean, integer, number, text
from hmas_mj.config.fields import Field, section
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


def plugin_params(cls: Any, raw: Mapping[str, Any], where: str, source: str) -> Any:
    """A plug-in's own parameters from its scenario table ``raw`` (``where``: the key path, for messages).

    A plug-in declares them as a nested dataclass ``Params``: each field a key, with a default, declared
    with :func:`hmas_mj.config.fields.key` (its check and doc) or as a plain typed field (``float``,
    ``int``, ``bool`` or ``str``, checked by that type). Returns a ``Params`` instance (every key checked:
    unknown, missing and bad values are a ScenarioError naming ``where.key``), or None for a plug-in that
    declares none (then ``raw`` must be empty)."""
    spec = getattr(cls, "Params", None)
    name = getattr(cls, "__name__", str(cls))
    if spec is None:
        if raw:
            raise ScenarioError(
                f"{source}: {where}: {name} takes no parameters (it declares no Params), got {', '.join(raw)}"
            )
        return None
    if not dataclasses.is_dataclass(spec):
        raise ScenarioError(f"{source}: {where}: {name}.Params is not a dataclass")
    fields = {}
    for f in dataclasses.fields(spec):
        if "check" in f.metadata:
            fields[f.name] = Field(f.metadata["check"], _default_of(f), f.metadata["doc"])
        else:
            check = _TYPE_CHECKS.get(f.type if isinstance(f.type, str) else getattr(f.type, "__name__", ""))
            if check is None:
                raise ScenarioError(
                    f"{source}: {where}: {name}.Params.{f.name} has type {f.type!r}: declare it with "
                    "hmas_mj.config.fields.key(check, default, doc), or as float, int, bool or str"
                )
            fields[f.name] = Field(check, _default_of(f))
    try:
        return spec(**section(dict(raw), where, fields))
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e.args[0]}") from None


def _default_of(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


_TYPE_CHECKS = {"float": number, "int": integer, "bool": boolean, "str": text}


def build_plugin(cls: Any, args: tuple, raw: Mapping[str, Any], where: str, source: str) -> Any:
    """``cls(*args)``, with ``params=`` its checked parameters where it declares ``Params``."""
    params = plugin_params(cls, raw, where, source)
    return cls(*args) if params is None else cls(*args, params=params)
