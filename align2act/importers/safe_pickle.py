"""A restricted unpickler for ScenarioNet files: builtins containers/scalars and numpy arrays only.

ScenarioNet scenario descriptions are pickled dicts of numpy arrays. A pickle can name any importable
callable and have it called while loading, so files a user hands us are read by an unpickler whose
`find_class` admits a fixed allow-list and refuses everything else *before* it is imported or called.

Even allowed constructors can turn a few bytes into gigabytes (`bytearray(2**31)`, `set(range(2**26))`,
an ndarray of a huge declared shape, a memo index of 2**28 that makes the C unpickler grow its memo table),
so the loader also bounds what it allocates: the opcodes are walked once before loading (memo indices
must be ones the pickle could have filled), and the size-taking constructors are wrapped to charge a
per-file byte budget (`alloc_budget`) and to refuse a request beyond it.
"""

from __future__ import annotations

import copyreg
import io
import pickle
import pickletools
import warnings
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
    with warnings.catch_warnings():  # numpy 1.x warns on looking up `np.bool` (a numpy 2 name)
        warnings.simplefilter("ignore", FutureWarning)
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


class PickleTooLargeError(UnsafePickleError):
    """A pickle that asks for more memory than its size can justify; refused before allocating it."""


MAX_PICKLE_BYTES = 1 << 30  # a ScenarioNet scenario is a few MB
MAX_ITEMS = 1 << 22  # elements one constructor may create from a lazy argument (range, an ndarray view)


def alloc_budget(size: int) -> int:
    """Bytes the size-taking constructors may allocate while loading a pickle of `size` bytes. Real
    ScenarioNet files carry their array data inline (already counted in `size`) and ask the constructors
    for next to nothing; the floor leaves room for small files with many arrays."""
    return (16 << 20) + 8 * size


# Argument bytes of every opcode, indexed by the opcode byte: >= 0 a fixed size; _LINES1/_LINES2 one or two
# newline-terminated lines; _PREFIXED a length prefix (`_PREFIX[code]` bytes, signed for 4-byte BINSTRING);
# _INVALID not an opcode.
_INVALID, _LINES1, _LINES2, _PREFIXED = -1, -2, -3, -4


def _opcode_tables() -> tuple[list[int], list[tuple[int, bool]]]:
    fixed, prefix = [_INVALID] * 256, [(0, False)] * 256
    for op in pickletools.opcodes:
        code, arg = op.code.encode("latin-1")[0], op.arg
        if arg is None:
            fixed[code] = 0
        elif arg.n >= 0:
            fixed[code] = arg.n
        elif arg.n == pickletools.UP_TO_NEWLINE:
            fixed[code] = _LINES2 if arg.name == "stringnl_noescape_pair" else _LINES1
        else:
            fixed[code] = _PREFIXED
            prefix[code] = ({pickletools.TAKEN_FROM_ARGUMENT1: 1, pickletools.TAKEN_FROM_ARGUMENT4: 4,
                             pickletools.TAKEN_FROM_ARGUMENT4U: 4, pickletools.TAKEN_FROM_ARGUMENT8U: 8}[arg.n],
                            arg.n == pickletools.TAKEN_FROM_ARGUMENT4)
    return fixed, prefix


_FIXED, _PREFIX = _opcode_tables()
_PUT, _LONG_BINPUT = ord("p"), ord("r")
_STOP = ord(".")


def check_opcodes(data: bytes, source: str = "<pickle>") -> None:
    """Walk the opcodes without running them: unknown opcodes, truncation and memo indices beyond the byte
    offset they appear at (no pickle can have memoised more objects than it has bytes; a larger index makes
    the C unpickler allocate a table that large) are refused. One tight loop: it runs over every opcode
    of a multi-MB file before the real load."""
    n, i = len(data), 0
    fixed, find = _FIXED, data.find
    while i < n:
        code = data[i]
        size = fixed[code]
        if size >= 0:
            if code == _LONG_BINPUT:
                idx = int.from_bytes(data[i + 1:i + 5], "little")
                if idx > i:
                    _memo_error(source, idx, i)
            elif code == _STOP:
                return
            i += 1 + size
        elif size == _PREFIXED:
            width, signed = _PREFIX[code]
            start = i + 1 + width
            if start > n:
                break
            length = int.from_bytes(data[i + 1:start], "little", signed=signed)
            if length < 0:
                raise pickle.UnpicklingError(f"{source}: negative length {length} at byte {i + 1}")
            i = start + length
        elif size == _INVALID:
            raise pickle.UnpicklingError(f"{source}: invalid pickle opcode {code:#04x} at byte {i}")
        else:
            j = find(b"\n", i + 1)
            if size == _LINES2 and j >= 0:
                j = find(b"\n", j + 1)
            if j < 0:
                break
            if code == _PUT:
                idx = _int_line(data[i + 1:j])
                if idx > i:
                    _memo_error(source, idx, i)
            i = j + 1
    raise pickle.UnpicklingError(f"{source}: pickle data was truncated (no STOP opcode before byte {n})")


def _memo_error(source: str, idx: int, at: int):
    raise PickleTooLargeError(f"{source}: memo index {idx} at byte {at} is beyond what a pickle of that length "
                              "can have stored; refused (it would allocate a table that large)")


def _int_line(line: bytes) -> int:
    try:
        return int(line)
    except ValueError:
        raise pickle.UnpicklingError(f"bad memo index {line[:20]!r}") from None


class _Budget:
    """The bytes the wrapped constructors may still allocate for one pickle."""

    def __init__(self, source: str, limit: int) -> None:
        self.source, self.left, self.limit = source, limit, limit

    def charge(self, nbytes: int, what: str) -> None:
        if nbytes > self.left:
            raise PickleTooLargeError(f"{self.source}: {what} asks for {nbytes} bytes, more than a pickle of this "
                                      f"size may allocate ({self.limit} bytes in all); refused")
        self.left -= nbytes

    def items(self, arg, what: str) -> None:
        """A lazy argument (a range, an ndarray) that a constructor could expand into Python objects."""
        if isinstance(arg, range):
            n = len(arg)
        elif isinstance(arg, np.ndarray):
            n = int(arg.size)
        else:
            return
        if n > MAX_ITEMS:
            raise PickleTooLargeError(f"{self.source}: {what} of {n} elements; refused (at most {MAX_ITEMS})")
        self.charge(64 * n, what)  # a Python object and a pointer per element, roughly

    def array(self, shape, dtype, what: str) -> None:
        try:
            dims = tuple(int(d) for d in (shape if isinstance(shape, (tuple, list)) else (shape,)))
            itemsize = np.dtype(dtype).itemsize
        except (TypeError, ValueError):
            return  # numpy itself will refuse it; nothing to allocate
        count = 1
        for d in dims:
            count *= max(d, 0)
        self.charge(count * max(itemsize, 1), what)


class RestrictedUnpickler(pickle.Unpickler):
    """`pickle.Unpickler` whose `find_class` admits only the allow-list above."""

    def __init__(self, file, source: str = "<pickle>", budget: int | None = None) -> None:
        super().__init__(file)
        self._source = source
        self._budget = _Budget(source, alloc_budget(MAX_PICKLE_BYTES) if budget is None else budget)

    def find_class(self, module: str, name: str):
        if not is_allowed(module, name):
            raise UnsafePickleError(
                f"{self._source}: refused global '{module}.{name}' — only builtins containers/scalars and "
                "numpy arrays may appear in a scenario pickle; nothing was executed")
        if module == "numpy._core.multiarray" and not hasattr(np, "_core"):
            module = "numpy.core.multiarray"  # numpy 1.x reading a numpy-2 pickle
        found = super().find_class(module, name)
        return _bounded(found, module, name, self._budget)

    def persistent_load(self, pid):  # persistent ids would be a second way to smuggle objects in
        raise UnsafePickleError(f"{self._source}: refused persistent id {pid!r}")


# Only the constructors that take a size are wrapped; containers (list, set, ...) are not, since they are
# also passed as values (a defaultdict's factory) and only expand what the file or a bounded range holds.
_SIZED = {"bytes": bytes, "bytearray": bytearray}


def _bounded(found, module: str, name: str, budget: _Budget):
    """The allowed callable, wrapped where its arguments can ask for memory the file does not hold."""
    if module in ("builtins", "__builtin__"):
        if name in _SIZED:
            cls = _SIZED[name]

            def sized(*args, **kwargs):
                if args and isinstance(args[0], int) and not isinstance(args[0], bool):
                    budget.charge(max(args[0], 0), f"{name}({args[0]})")
                budget.items(args[0] if args else None, name)
                return cls(*args, **kwargs)
            sized.wrapped_type = cls
            return sized
        if name == "range":
            def bounded_range(*args):
                r = range(*args)
                budget.items(r, "range")  # charged up front: set(range(2**26)) would take gigabytes
                return r
            return bounded_range
        return found
    if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name == "_reconstruct":
        def reconstruct(subtype, shape, dtype):
            if shape != (0,):  # ndarray.__reduce__ always writes (0,) and fills the array by BUILD from file bytes
                budget.array(shape, dtype, f"numpy array of shape {shape!r}")
            return found(_unwrap(subtype), shape, dtype)
        return reconstruct
    if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name == "scalar":
        def scalar(dtype, *args):
            if not (isinstance(dtype, np.dtype) and dtype.itemsize <= 64):  # the common case, checked cheaply
                budget.array((), dtype, f"numpy scalar of dtype {dtype!r}")
            return found(dtype, *args)
        return scalar
    if module == "numpy" and name == "ndarray":
        def ndarray(shape, dtype=float, *args, **kwargs):
            budget.array(shape, dtype, f"numpy array of shape {shape!r}")
            return found(shape, dtype, *args, **kwargs)
        ndarray.wrapped_type = found
        return ndarray
    if module == "copyreg" and name == "_reconstructor":
        def reconstructor(cls, base, state):
            cls, base = _unwrap(cls), _unwrap(base)
            if not (isinstance(cls, type) and isinstance(base, type)):
                raise UnsafePickleError(f"{budget.source}: copyreg._reconstructor needs classes, got {cls!r}, {base!r}")
            if isinstance(state, int) and not isinstance(state, bool):
                budget.charge(max(state, 0), f"{base.__name__}({state})")
            budget.items(state, base.__name__)
            return copyreg._reconstructor(cls, base, state)
        return reconstructor
    return found


def _unwrap(obj):
    """The class behind a wrapped constructor (classes are also passed as arguments, e.g. to _reconstruct)."""
    return getattr(obj, "wrapped_type", obj)


def safe_loads(data: bytes, source: str = "<bytes>"):
    """Unpickle `data` with the restricted unpickler, within a memory budget for its size. Raises
    UnsafePickleError (PickleTooLargeError for an oversized request) or pickle errors."""
    data = bytes(data)
    if len(data) > MAX_PICKLE_BYTES:
        raise PickleTooLargeError(f"{source}: {len(data)} bytes, more than a scenario pickle may hold "
                                  f"({MAX_PICKLE_BYTES})")
    check_opcodes(data, source)
    return RestrictedUnpickler(io.BytesIO(data), source, budget=alloc_budget(len(data))).load()


def safe_load(path: str | Path):
    """Read a pickle file with the restricted unpickler (the path is named in every error)."""
    path = Path(path)
    size = path.stat().st_size
    if size > MAX_PICKLE_BYTES:
        raise PickleTooLargeError(f"{path}: {size} bytes, more than a scenario pickle may hold ({MAX_PICKLE_BYTES})")
    return safe_loads(path.read_bytes(), str(path))
