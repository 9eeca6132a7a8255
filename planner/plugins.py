"""Plug-ins named by reference: `package.module:name` (importable) or `path/to/file.py:name`."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from planner.errors import BadInputError


class PluginError(BadInputError):
    """A plug-in reference that names nothing usable: no such module, file or name, or a wrong signature."""


def split_reference(ref: str) -> tuple[str, str]:
    """`module:name` -> (module, name), or a PluginError saying what the form is."""
    module, sep, name = ref.rpartition(":")
    if not sep or not module or not name or not name.isidentifier():
        raise PluginError(f"plug-in {ref!r}: expected 'package.module:name' or 'path/to/file.py:name'")
    return module, name


def is_file_reference(ref: str) -> bool:
    """Whether a reference names a Python file rather than an importable module."""
    return split_reference(ref)[0].endswith(".py")


def load_reference(ref: str, *, base_dir: str | Path = ".") -> object:
    """The object a reference names; a file path is taken relative to `base_dir`."""
    module_name, name = split_reference(ref)
    module = _load_file(ref, Path(base_dir) / module_name) if module_name.endswith(".py") \
        else _import(ref, module_name)
    try:
        return getattr(module, name)
    except AttributeError:
        raise PluginError(f"plug-in {ref!r}: {module_name} has no {name!r}") from None


def _import(ref: str, module_name: str) -> object:
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name is not None and module_name.startswith(err.name):
            raise PluginError(f"plug-in {ref!r}: no module named {err.name!r}") from None
        raise  # the plug-in itself imports something missing: its own bug, shown whole


def _load_file(ref: str, path: Path) -> object:
    path = path.resolve()
    if not path.is_file():
        raise PluginError(f"plug-in {ref!r}: no file {path}")
    # One module per file, registered so that its classes pickle and its dataclasses resolve.
    key = "wetbed_plugin_" + hashlib.sha1(str(path).encode()).hexdigest()[:12]
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"plug-in {ref!r}: {path} is not a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[key]
        raise
    return module
