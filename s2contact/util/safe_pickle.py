"""Reading untrusted pickles (dataset annotations, MANO) without running code or corrupting memory.

A restricted unpickler alone stops a pickle from calling arbitrary functions, but NumPy's own
reconstruction is not safe against crafted input: a dtype whose state claims an object field over
raw bytes makes NumPy read those bytes as object pointers and the process dies (SIGSEGV), and
SciPy's ``todense`` of a CSC matrix with out-of-range indices writes out of bounds. So no NumPy or
SciPy code ever sees the pickle's values here:

- the pickle's NumPy and SciPy globals resolve to pure-Python stand-ins that only record their
  arguments and state;
- every array is rebuilt with ``np.frombuffer`` from a bytes buffer, after checking that its dtype
  is a plain boolean or numeric one (no object, structured or void dtypes) and that the buffer
  holds exactly ``prod(shape)`` items;
- a CSC matrix (MANO's ``J_regressor``) is rebuilt from its checked arrays and validated with
  ``check_format(full_check=True)`` before it is densified;
- anything else outside the allow-list raises `DisallowedGlobal`, and every malformed stream a
  `LoaderError` naming the file (both are ValueErrors);
- no size the pickle asks for is allocated beyond what the file could hold (`_Budget`): a
  ``bytearray(n)``, ``bytes(n)``, BYTEARRAY8 buffer or array larger than the file, all of them
  together beyond twice its size, or a sparse matrix whose dense form is larger than the file,
  raises `PickleTooLarge` before the allocation; only the ``latin1`` codec is run; the unpickler is
  the pure-Python one, whose memo is a dict (the C one grows an array to any memo index a 10-byte
  pickle names), reading through `_Bounded` so that no declared length is read past the file's end;
  and an object the pickle shares many times is resolved once, not once per reference.

`safe_load` returns plain Python containers, NumPy arrays and scalars, and instances of the stand-in
classes the caller allows (their ``__dict__`` filled, nothing run).
"""

from __future__ import annotations

import io
import math
import pickle
import re
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
import scipy.sparse

_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}
_DTYPE_CODE = re.compile(r"^[<>|=]?(\?|b1|[iu][1248]|f[248]|c(8|16)|[SU]\d+)$")  # no pointers inside
ALLOC_FACTOR = 2  # all buffers and arrays of one load together: at most this many times the file's size


class LoaderError(ValueError):
    """A file a loader cannot use; the message names the file and what in it is wrong. A ValueError,
    so every pre-check that catches ValueError catches it."""


class MissingFile(LoaderError, FileNotFoundError):
    """A file or folder a loader needs is not there; both a LoaderError and a FileNotFoundError."""


class DisallowedGlobal(LoaderError, pickle.UnpicklingError):
    """A pickle refers to a class or function outside the allow-list."""


class PickleTooLarge(LoaderError):
    """A pickle asks for more memory than its own size could hold; refused before allocating."""


class _Budget:
    """What one load may allocate, and the allow-listed constructors that draw on it.

    No single buffer or array may be larger than the pickle itself (`size`, the bytes from where
    the load starts), and all of them together at most `ALLOC_FACTOR` times that: a valid pickle
    holds every array's bytes once, and they are materialised at most twice (a bytes buffer, then
    the array copied from it), so only a pickle that asks for memory it does not hold is refused.
    """

    def __init__(self, source: Path | str, size: int) -> None:
        self.source, self.size, self.spent = source, size, 0

    def charge(self, n: int, what: str) -> None:
        """Count `n` bytes about to be allocated for a `what`, or raise `PickleTooLarge`."""
        if n > self.size:
            raise PickleTooLarge(
                f"{self.source}: the pickle asks for a {what} of {n} bytes, more than the {self.size} bytes the file holds"
            )
        self.spent += n
        if self.spent > ALLOC_FACTOR * self.size:
            raise PickleTooLarge(
                f"{self.source}: the pickle asks for {self.spent} bytes of buffers and arrays in all (the last a {what}), "
                f"more than {ALLOC_FACTOR} times the {self.size} bytes the file holds"
            )

    def buffer(self, cls: type[bytes] | type[bytearray]) -> Any:
        """``bytes(...)`` or ``bytearray(...)`` as a pickle calls them, sized and charged first."""

        def make(source: Any = b"", encoding: str | None = None) -> bytes | bytearray:
            if isinstance(source, str):  # bytearray in protocol 0-2 pickles: (text, "latin-1")
                source = self.encode(source, encoding)
            if isinstance(source, int):
                if source < 0:
                    raise ValueError(f"{cls.__name__}({source}): negative size")
                self.charge(source, cls.__name__)
            elif isinstance(source, (bytes, bytearray, list, tuple)):
                self.charge(len(source), cls.__name__)
            else:
                raise ValueError(f"{cls.__name__} of a {type(source).__name__} is not read")
            return cls(source)

        make.__name__ = make.__qualname__ = cls.__name__
        return make

    def encode(self, text: Any, encoding: Any = None) -> bytes:
        """``_codecs.encode(text, "latin1")``, how pickle writes bytes; no other codec (some expand
        their input, and chained they would grow a few bytes into any size)."""
        if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
            raise ValueError(f"only _codecs.encode(str, 'latin1') is read, not of a {type(text).__name__} with {encoding!r}")
        self.charge(len(text), "bytes buffer")
        return text.encode("latin1")

    def reconstruct(self, cls: Any, *args: Any) -> _Array:
        """Stand-in for ``numpy.core.multiarray._reconstruct``."""
        if cls is not _NDArray:
            raise ValueError(f"only numpy.ndarray is reconstructed, not {cls!r}")
        return _Array(self)

    def scalar(self, dtype: Any, raw: Any = None) -> np.generic:
        """Stand-in for ``numpy.core.multiarray.scalar``."""
        return self.array(raw, dtype, (), "C")[()]

    def frombuffer(self, buf: Any, dtype: Any, shape: Any, order: Any) -> np.ndarray:
        """Stand-in for ``numpy.core.numeric._frombuffer`` (pickle protocol 5)."""
        return self.array(buf, dtype, shape, order)

    def array(self, raw: Any, dtype: Any, shape: Any, order: Any) -> np.ndarray:
        """A writable copy of `raw` read as `dtype` and `shape`, every part checked and the copy
        charged first."""
        if isinstance(dtype, np.dtype):  # only ever our own resolved dtypes
            resolved = dtype
        elif isinstance(dtype, _DType):
            resolved = dtype.resolve()
        else:
            raise ValueError(f"array dtype must be a numpy dtype, got {type(dtype).__name__}")
        if not isinstance(raw, (str, bytes, bytearray)):  # str: Python 2 pickles read with encoding="latin1"
            raise ValueError(f"array data must be bytes, got {type(raw).__name__} (object arrays are not read)")
        shape = _shape(shape)
        count = math.prod(shape)
        if count * resolved.itemsize != len(raw):
            raise ValueError(
                f"array of shape {shape} and dtype {resolved} needs {count * resolved.itemsize} bytes, the pickle has {len(raw)}"
            )
        if isinstance(raw, str):
            raw = self.encode(raw, "latin1")
        self.charge(len(raw), f"array of shape {shape}")
        return np.frombuffer(raw, dtype=resolved, count=count).reshape(shape, order="F" if order == "F" else "C").copy(order="K")


class _DType:
    """Stand-in for ``numpy.dtype(code, align, copy)``; its pickled state carries the byte order."""

    def __init__(self, code: Any = None, *args: Any) -> None:
        self.code, self.order, self.structured = code, None, False

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) > 1:
            self.order = state[1]
            self.structured = any(x is not None for x in state[2:4])  # names, fields

    def resolve(self) -> np.dtype:
        if self.structured:
            raise ValueError("structured dtypes are not read (only boolean, numeric and fixed-width string arrays are)")
        code = self.code.decode("latin1") if isinstance(self.code, bytes) else self.code
        if not isinstance(code, str) or not _DTYPE_CODE.match(code):
            raise ValueError(f"dtype {code!r} is not read (only boolean, numeric and fixed-width string arrays are)")
        prefix = self.order if self.order in ("<", ">", "=") else ""  # "|": no byte order
        return np.dtype(code if code[0] in "<>|=" else prefix + code)


class _NDArray:
    """Stand-in for the ``numpy.ndarray`` class a pickle names (only passed to `_reconstruct`)."""


class _Array:
    """Stand-in for an array being unpickled: ``_reconstruct(...)`` then its state
    ``(version, shape, dtype, fortran, raw)``; `array` is rebuilt from the checked state."""

    array: np.ndarray

    def __init__(self, budget: _Budget) -> None:
        self.budget = budget

    def __setstate__(self, state: Any) -> None:
        if not isinstance(state, tuple) or len(state) not in (4, 5):
            raise ValueError(f"array state must be a 4- or 5-tuple, got {type(state).__name__}")
        shape, dtype, fortran, raw = state[-4:]
        self.array = self.budget.array(raw, dtype, shape, "F" if fortran is True else "C")


def _reconstructor(cls: Any, base: Any, state: Any) -> Any:
    """``copyreg._reconstructor`` as protocol 0-1 pickles use it for plain classes: ``object.__new__(cls)``
    (other bases would run a builtin's constructor, e.g. ``bytearray(2**40)``)."""
    if base is not object or state is not None or not isinstance(cls, type):
        raise ValueError(f"copyreg._reconstructor is read only as (class, object, None), not with base {getattr(base, '__name__', base)!r}")
    return object.__new__(cls)


def _shape(shape: Any) -> tuple[int, ...]:
    if not isinstance(shape, tuple) or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise ValueError(f"array shape must be a tuple of non-negative integers, got {shape!r}")
    return shape


class CSCState:
    """Stand-in for ``scipy.sparse.csc_matrix``: its state (data, indices, indptr, shape) is kept
    and rebuilt, checked, by `dense`; `max_bytes` (the file's size, set by `safe_load`) bounds the
    dense array."""

    max_bytes = 0

    def __setstate__(self, state: Any) -> None:
        if not isinstance(state, dict):
            raise ValueError(f"sparse matrix state must be a dict, got {type(state).__name__}")
        self.state = state


def dense(value: CSCState, where: str) -> np.ndarray:
    """The checked dense array of a sparse matrix from a pickle (after `safe_load`); one larger than
    the file it came from is refused before it is allocated (MANO's J_regressor is 16 x 778)."""
    s = value.state
    shape = s.get("_shape", s.get("shape"))
    parts = {k: s.get(k) for k in ("data", "indices", "indptr")}
    if not (isinstance(shape, tuple) and len(shape) == 2 and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise LoaderError(f"{where}: sparse matrix shape must be two non-negative integers, got {shape!r}")
    for k, v in parts.items():
        if not isinstance(v, np.ndarray) or v.ndim != 1:
            raise LoaderError(f"{where}: sparse matrix field {k!r} must be a 1-D array")
    if parts["indices"].dtype.kind not in "iu" or parts["indptr"].dtype.kind not in "iu":
        raise LoaderError(f"{where}: sparse matrix indices must be integers")
    size = math.prod(shape) * parts["data"].dtype.itemsize
    if size > value.max_bytes:
        raise PickleTooLarge(
            f"{where}: sparse matrix of shape {shape} would take {size} bytes dense, more than the {value.max_bytes} bytes the file holds"
        )
    try:
        m = scipy.sparse.csc_matrix((parts["data"], parts["indices"], parts["indptr"]), shape=shape)
        m.check_format(full_check=True)
    except (ValueError, TypeError, IndexError) as err:
        raise LoaderError(f"{where}: invalid sparse matrix ({err})") from err
    return m.toarray()


def _globals(budget: _Budget) -> dict[tuple[str, str], Any]:
    """The allow-list of one load: what NumPy's and Python's own pickles of arrays, scalars, bytes
    and plain objects name, each a stand-in or a constructor bounded by `budget`."""
    core, numeric = ("numpy.core.multiarray", "numpy._core.multiarray"), ("numpy.core.numeric", "numpy._core.numeric")
    return {
        **{(m, "_reconstruct"): budget.reconstruct for m in core},
        **{(m, "scalar"): budget.scalar for m in core},
        **{(m, "_frombuffer"): budget.frombuffer for m in numeric},
        ("numpy", "ndarray"): _NDArray,
        ("numpy", "dtype"): _DType,
        ("copyreg", "_reconstructor"): _reconstructor,
        ("builtins", "object"): object,
        ("builtins", "set"): set,
        ("builtins", "bytes"): budget.buffer(bytes),  # bytes in protocol-0/1 pickles
        ("builtins", "bytearray"): budget.buffer(bytearray),
        ("_codecs", "encode"): budget.encode,  # bytes in protocol-2 pickles written by Python 3
    }


SPARSE_GLOBALS: dict[tuple[str, str], type] = {(m, "csc_matrix"): CSCState for m in ("scipy.sparse.csc", "scipy.sparse._csc")}


class _Bounded:
    """The rest of a seekable binary stream; no read asks for more than it holds, so a length the
    pickle declares is never allocated beyond the file, and a short read or an unterminated line is
    a truncated pickle (the pure-Python unpickler does not check either)."""

    def __init__(self, file: IO[bytes]) -> None:
        start = file.tell()
        self.file, self.size = file, file.seek(0, io.SEEK_END) - start
        file.seek(start)
        self.left = self.size

    def read(self, n: int = -1) -> bytes:
        data = self.file.read(self.left if n < 0 else min(n, self.left))
        self.left -= len(data)
        if len(data) < n:
            raise pickle.UnpicklingError("pickle data was truncated")
        return data

    def readline(self) -> bytes:
        line = self.file.readline(self.left)
        self.left -= len(line)
        if not line.endswith(b"\n"):
            raise pickle.UnpicklingError("pickle data was truncated")
        return line


class _Unpickler(pickle._Unpickler):
    """The pure-Python unpickler (its memo is a dict: CPython's C one grows an array to any index a
    10-byte pickle names) with the allow-list, a bounded BYTEARRAY8 and no state set on classes."""

    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, file: _Bounded, source: Path | str, allowed: Mapping[tuple[str, str], Any], budget: _Budget):
        super().__init__(file, encoding="latin1")  # latin1: Python 2 pickles (HO-3D, MANO) hold NumPy bytes
        self.source, self.allowed, self.budget = source, allowed, budget

    def find_class(self, module: str, name: str) -> Any:
        try:
            return self.allowed[(_PY2_MODULES.get(module, module), name)]
        except KeyError:
            raise DisallowedGlobal(
                f"{self.source}: the pickle refers to {module}.{name}, which is not allowed "
                "(only NumPy arrays and the dataset's own record classes are read)"
            ) from None

    def load_bytearray8(self) -> None:
        (n,) = struct.unpack("<Q", self.read(8))
        self.budget.charge(n, "bytearray")
        b = bytearray(n)
        self.readinto(b)  # a short read raises (`_Bounded`)
        self.append(b)

    def load_build(self) -> None:
        if isinstance(self.stack[-2], type) or callable(self.stack[-2]):
            raise ValueError(f"the pickle sets state on {self.stack[-2]!r}; only objects take state, not classes or functions")
        super().load_build()

    dispatch[pickle.BYTEARRAY8[0]] = load_bytearray8
    dispatch[pickle.BUILD[0]] = load_build


def _resolve(value: Any, stand_ins: tuple[type, ...], max_bytes: int, seen: dict[int, tuple[Any, Any]]) -> Any:
    """`value` with every array stand-in replaced by its array, inside containers and stand-ins;
    each object once (`seen`), so a pickle that shares one list many times is not expanded."""
    if id(value) in seen:
        return seen[id(value)][1]
    if isinstance(value, _Array):
        if not hasattr(value, "array"):
            raise ValueError("an array in the pickle has no state")
        out = value.array
    elif isinstance(value, _DType):
        out = value.resolve()
    elif isinstance(value, dict):
        out = {_resolve(k, stand_ins, max_bytes, seen): _resolve(v, stand_ins, max_bytes, seen) for k, v in value.items()}
    elif isinstance(value, (list, tuple, set, frozenset)):
        out = type(value)(_resolve(v, stand_ins, max_bytes, seen) for v in value)
    else:
        out = value
        if isinstance(value, CSCState):
            value.max_bytes = max_bytes
        if isinstance(value, (*stand_ins, CSCState)) and isinstance(getattr(value, "__dict__", None), dict):
            for k, v in list(vars(value).items()):
                setattr(value, k, _resolve(v, stand_ins, max_bytes, seen))
    seen[id(value)] = (value, out)  # `value` kept alive, so its id is not reused
    return out


def safe_load(file: IO[bytes], source: Path | str, classes: Mapping[tuple[str, str], type] | None = None, sparse: bool = False) -> Any:
    """Unpickle the seekable stream `file` (named `source` in errors) allowing only NumPy arrays and
    scalars, the stand-in `classes` ((module, name) -> class) and, with `sparse`, CSC matrices (see
    `dense`). Every error is a `LoaderError` naming `source`: `DisallowedGlobal` for a global
    outside the allow-list, `PickleTooLarge` for a size the file could not hold (see `_Budget`)."""
    stream = _Bounded(file)
    budget = _Budget(source, stream.size)
    allowed = {**_globals(budget), **(SPARSE_GLOBALS if sparse else {}), **(classes or {})}
    try:
        loaded = _Unpickler(stream, source, allowed, budget).load()
        return _resolve(loaded, tuple(classes.values()) if classes else (), stream.size, {})
    except LoaderError:
        raise
    except ValueError as err:
        raise LoaderError(f"{source}: not a readable pickle ({err})") from err
    except (
        pickle.UnpicklingError,
        EOFError,
        TypeError,
        AttributeError,
        IndexError,
        KeyError,
        MemoryError,
        RecursionError,
        OverflowError,
        struct.error,
    ) as err:
        raise LoaderError(f"{source}: not a readable pickle, truncated or corrupt? ({type(err).__name__}: {err})") from err
