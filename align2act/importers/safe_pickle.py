"""A restricted unpickler for ScenarioNet files: builtins containers/scalars and numpy arrays only.

ScenarioNet scenario descriptions are pickled dicts of numpy arrays. A pickle can name any importable
callable and have it called while loading, so files a user hands us are read by an unpickler whose
`find_class` admits a fixed allow-list and refuses everything else *before* it is imported or called.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from .common import ScenarioImportError

# (module, name) pairs that may appear in a pickle. Only constructors of plain data: no callables with
# side effects (os.system, eval, getattr, ...), no arbitrary classes.
_BUILTINS = {"dict", "list", "tuple", "set", "frozenset", "int", "float", "complex", "bool", "str",
             "bytes", "bytearray", "slice", "range"}
_NUMPY_CORE = {"_reconstruct", "scalar"}  # numpy.core.multiarray / numpy._core.multiarray
_NUMPY_TOP = {"ndarray", "dtype"}
_COLLECTIONS = {"OrderedDict", "defaultdict"}


def _numpy_scalar_types() -> set[str]:
    names = {"bool_", "bool", "float16", "float32", "float64", "longdouble", "complex64", "complex128",
             "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "str_", "bytes_"}
    return {n for n in names if hasattr(np, n)}


_NUMPY_SCALARS = _numpy_scalar_types()


def is_allowed(module: str, name: str) -> bool:
    """Whether the global `module.name` may be referenced by a pickle we load."""
    if module in ("builtins", "__builtin__"):
        return name in _BUILTINS
    if module in ("numpy.core.multiarray", "numpy._core.multiarray"):
        return name in _NUMPY_CORE
    if module == "numpy":
        return name in _NUMPY_TOP or name in _NUMPY_SCALARS
    if module in ("numpy.dtypes",):
        return name.endswith("DType")  # numpy 2 dtype classes (Float64DType, ...): plain data types
    if module == "collections":
        return name in _COLLECTIONS
    if module == "copyreg":
        return name == "_reconstructor"  # used by protocol-0/1 pickles of builtins subclasses
    return False


class UnsafePickleError(ScenarioImportError):
    """A pickle that names a global outside the allow-list; nothing from it was executed."""


class RestrictedUnpickler(pickle.Unpickler):
    """`pickle.Unpickler` whose `find_class` admits only the allow-list above."""

    def __init__(self, file, source: str = "<pickle>") -> None:
        super().__init__(file)
        self._source = source

    def find_class(self, module: str, name: str):
        if not is_allowed(module, name):
            raise UnsafePickleError(
                f"{self._source}: refused global '{module}.{name}' — only builtins containers/scalars and "
                "numpy arrays may appear in a scenario pickle; nothing was executed")
        if module == "numpy._core.multiarray" and not hasattr(np, "_core"):
            module = "numpy.core.multiarray"  # numpy 1.x reading a numpy-2 pickle
        return super().find_class(module, name)

    def persistent_load(self, pid):  # persistent ids would be a second way to smuggle objects in
        raise UnsafePickleError(f"{self._source}: refused persistent id {pid!r}")


def safe_loads(data: bytes, source: str = "<bytes>"):
    """Unpickle `data` with the restricted unpickler. Raises UnsafePickleError or pickle errors."""
    return RestrictedUnpickler(io.BytesIO(data), source).load()


def safe_load(path: str | Path):
    """Read a pickle file with the restricted unpickler (the path is named in every error)."""
    path = Path(path)
    with open(path, "rb") as f:
        return RestrictedUnpickler(f, str(path)).load()
