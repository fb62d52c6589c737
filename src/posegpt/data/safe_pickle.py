"""Reading the publishers' pickles (HumanAct12Poses, GRAB) without running their code.

A pickle is a program: unpickling it with the standard tools can call any importable
function, and a "mirror" of a dataset may be crafted to do so. :class:`SafeUnpickler`
resolves only an allow-list of globals, the ones plain containers and numpy arrays need,
and refuses everything else before it is called, so a refused file has run nothing.

An allow-list of names is not enough on its own: numpy's reconstructors trust their
arguments (``dtype.__setstate__`` given a state numpy never writes crashes the
interpreter), so every allowed name resolves to a wrapper that accepts only the
arguments numpy's own pickles hold (plain dtypes such as ``'f4'`` or ``'O8'``, the empty
placeholder array, data of exactly the declared size), and the BUILD opcode may only set
the state of such a dtype or placeholder array, once, to a state checked the same way.
:func:`load_pickle` reads a ``.pkl``; :func:`load_npz` reads an ``.npz`` whose object
members (GRAB's nested dicts) are pickles, with the same rules.
"""

from __future__ import annotations

import collections
import io
import math
import pickle
import re
import reprlib
import struct
import zipfile
import zlib
from collections.abc import Callable, Collection
from functools import cache
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from posegpt.errors import BadInputError

try:
    from numpy._core import multiarray as _multiarray
except ImportError:  # numpy < 2
    from numpy.core import multiarray as _multiarray


class UnsafePickleError(BadInputError):
    """A pickle asked for a global outside the allow-list, or gave an allowed one arguments
    no data file holds (it would have run code, or crashed numpy)."""


class _Refused(Exception):
    """An allowed constructor called with arguments numpy's own pickles never hold."""


# The longest .npy header read: numpy's own limit (numpy.lib.format's max_header_size).
MAX_NPY_HEADER = 10_000

# The dtype codes numpy writes when it pickles a plain dtype: kind and item size.
_DTYPE_CODE = re.compile(r"[biufcSUVO]\d{1,4}")


class _NDArrayClass:
    """What ``numpy.ndarray`` resolves to: usable only as ``_reconstruct``'s first argument,
    never called or instantiated."""

    __slots__ = ()

    def __call__(self, *args: Any) -> None:
        raise _Refused("calling numpy.ndarray (numpy pickles an array through _reconstruct)")


_NDARRAY = _NDArrayClass()


def _plain_dtype(dtype: Any) -> bool:
    return isinstance(dtype, np.dtype) and dtype.names is None and dtype.subdtype is None


def _shape(shape: Any) -> bool:
    return type(shape) is tuple and all(type(n) is int and n >= 0 for n in shape)


def _dtype(code: Any, align: Any = False, copy: Any = True) -> np.dtype:
    # numpy writes (code, False, True); the numpy of Python 2 days wrote (code, 0, 1)
    if (
        not (type(code) is str and _DTYPE_CODE.fullmatch(code))
        or type(align) not in (bool, int)
        or align != 0
        or type(copy) not in (bool, int)
        or copy != 1
    ):
        raise _Refused(f"numpy.dtype{(code, align, copy)!r}")
    return np.dtype(code, False, True)  # a fresh copy, never numpy's shared instance


def _reconstruct(subtype: Any, shape: Any, typecode: Any) -> np.ndarray:
    if subtype is not _NDARRAY or not (type(shape) is tuple and shape == (0,)):
        raise _Refused("numpy's _reconstruct of anything but the empty placeholder array")
    if typecode not in (b"b", "b"):
        raise _Refused(f"numpy's _reconstruct with typecode {typecode!r}")
    return _multiarray._reconstruct(np.ndarray, (0,), b"b")


def _scalar(dtype: Any, data: Any = None) -> Any:
    if not _plain_dtype(dtype):
        raise _Refused("a numpy scalar of a dtype that is not a plain one")
    if dtype.hasobject:
        return data  # what numpy's own scalar() returns for an object scalar
    if type(data) is str:  # Python 2 pickles, read as latin-1
        data = data.encode("latin1")
    if type(data) is not bytes or len(data) != dtype.itemsize:
        raise _Refused(f"a numpy {dtype} scalar of {type(data).__name__} data")
    return _multiarray.scalar(dtype, data)


def _frombuffer(buffer: Any, dtype: Any, shape: Any, order: Any) -> np.ndarray:
    if (
        type(buffer) not in (bytes, bytearray)
        or not _plain_dtype(dtype)
        or dtype.hasobject
        or not _shape(shape)
        or order not in ("C", "F")
        or len(buffer) != math.prod(shape) * dtype.itemsize
    ):
        raise _Refused("numpy's _frombuffer with arguments that do not describe an array")
    return np.frombuffer(buffer, dtype=dtype).reshape(shape, order=order)


def _encode(text: Any, encoding: Any = "utf-8") -> bytes:
    if type(text) is not str or encoding not in ("latin1", "latin-1"):
        raise _Refused(f"_codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")  # how protocol-2 pickles store bytes


def _byte_string(kind: type) -> Callable[..., Any]:
    def make(*args: Any) -> Any:
        if not args:
            return kind()
        if len(args) == 1 and type(args[0]) in (bytes, bytearray):
            return kind(args[0])
        if kind is bytearray and len(args) == 2 and type(args[0]) is str:
            return bytearray(_encode(*args))
        raise _Refused(f"{kind.__name__} of {tuple(type(a).__name__ for a in args)}")

    return make


def _collection(kind: type) -> Callable[..., Any]:
    def make(*args: Any) -> Any:
        if not args:
            return kind()
        if len(args) == 1 and type(args[0]) in (list, tuple):
            return kind(args[0])
        raise _Refused(f"{kind.__name__} of {tuple(type(a).__name__ for a in args)}")

    return make


def _complex(*args: Any) -> complex:
    if len(args) > 2 or not all(type(a) in (int, float) for a in args):
        raise _Refused("complex of anything but numbers")
    return complex(*args)


@cache
def _allowed() -> dict[tuple[str, str], Any]:
    """(module, name) -> what a pickle of plain data may name, as the checking wrappers."""
    table: dict[tuple[str, str], Any] = {
        ("numpy", "ndarray"): _NDARRAY,
        ("numpy", "dtype"): _dtype,
        ("collections", "OrderedDict"): _collection(collections.OrderedDict),
        ("_codecs", "encode"): _encode,
    }
    for core in ("numpy.core", "numpy._core"):
        table[(f"{core}.multiarray", "_reconstruct")] = _reconstruct
        table[(f"{core}.multiarray", "scalar")] = _scalar
        table[(f"{core}.numeric", "_frombuffer")] = _frombuffer
    for builtins_name in ("builtins", "__builtin__"):
        table[(builtins_name, "set")] = _collection(set)
        table[(builtins_name, "frozenset")] = _collection(frozenset)
        table[(builtins_name, "complex")] = _complex
        table[(builtins_name, "bytes")] = _byte_string(bytes)
        table[(builtins_name, "bytearray")] = _byte_string(bytearray)
    return table


def _same(expected: tuple, state: Any) -> bool:
    """``state`` is exactly ``expected`` (same length, element types and values)."""
    return (
        type(state) is tuple
        and len(state) == len(expected)
        and all(type(a) is type(b) and a == b for a, b in zip(expected, state, strict=True))
    )


def _dtype_state_ok(dtype: np.dtype, state: Any) -> bool:
    """The state numpy writes for this plain dtype in one of the byte orders."""
    if type(state) is not tuple or len(state) != 8 or state[1] not in ("<", ">", "|"):
        return False
    return _same(dtype.newbyteorder(state[1]).__reduce__()[2], state)


def _array_state_ok(state: Any) -> bool:
    """(1, shape, plain dtype, fortran flag, data of exactly that many items)."""
    if type(state) is not tuple or len(state) != 5:
        return False
    version, shape, dtype, fortran, data = state
    if type(version) is not int or version != 1 or not _shape(shape) or type(fortran) is not bool:
        return False
    if not _plain_dtype(dtype):
        return False
    count = math.prod(shape)
    if dtype.hasobject:
        return type(data) is list and len(data) == count
    return type(data) in (bytes, bytearray, str) and len(data) == count * dtype.itemsize


class SafeUnpickler(pickle._Unpickler):
    """An unpickler that builds plain containers and numpy arrays and nothing else.

    The pure-Python unpickler, so that BUILD can be checked (the C one offers no hook).
    """

    dispatch: ClassVar[dict] = dict(pickle._Unpickler.dispatch)

    def __init__(self, file: io.IOBase, source: str) -> None:
        super().__init__(file, encoding="latin1")
        self.source = source
        self._built: set[int] = set()

    def find_class(self, module: str, name: str) -> Any:
        obj = _allowed().get((module, name))
        if obj is None:
            raise UnsafePickleError(
                f"{self.source}: refused to unpickle {module}.{name}: the file asks to call code, "
                "which a data file never needs (only plain containers and numpy arrays are "
                "accepted), and nothing was run; download the dataset again from its publisher"
            )
        return obj

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(f"{self.source}: refused a persistent reference in the pickle")

    def load_build(self) -> None:
        """BUILD: only a fresh dtype or placeholder array, once, to a checked state."""
        state = self.stack.pop()
        inst = self.stack[-1]
        if id(inst) in self._built or not (
            (isinstance(inst, np.dtype) and _dtype_state_ok(inst, state))
            or (type(inst) is np.ndarray and inst.size == 0 and _array_state_ok(state))
        ):
            raise _Refused(f"setting the state of a {type(inst).__name__} to {reprlib.repr(state)}")
        self._built.add(id(inst))
        inst.__setstate__(state)

    dispatch[pickle.BUILD[0]] = load_build

    def load_bytearray8(self) -> None:
        """BYTEARRAY8 without first allocating (and zeroing) the size the stream claims."""
        (size,) = struct.unpack("<Q", self.read(8))
        data = self.read(size)
        if len(data) != size:
            raise pickle.UnpicklingError("truncated bytearray")
        self.append(bytearray(data))

    dispatch[pickle.BYTEARRAY8[0]] = load_bytearray8


def _unpickle(file: io.IOBase, source: str) -> Any:
    try:
        return SafeUnpickler(file, source).load()
    except UnsafePickleError:
        raise
    except _Refused as err:
        raise UnsafePickleError(
            f"{source}: refused {err}: numpy's own pickles never hold that (a crafted or "
            "damaged file), and nothing was run; download the dataset again from its publisher"
        ) from None
    except Exception as err:  # whatever a damaged stream makes the allowed constructors raise
        raise BadInputError(
            f"{source}: truncated or corrupt pickle ({type(err).__name__}: {err})"
        ) from None


def load_pickle(path: str | Path) -> Any:
    """Unpickle a file with :class:`SafeUnpickler`; errors name the file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return _unpickle(f, str(path))
    except OSError as err:
        raise BadInputError(f"{path}: cannot read ({err.strerror or err})") from None


def read_npy_header(fp: io.IOBase) -> tuple[tuple[int, ...], bool, np.dtype]:
    """The shape, Fortran order and dtype an ``.npy`` stream's header declares (the stream
    is left at the data); ValueError for a stream that is not ``.npy``.

    The header's declared length is checked before the header is read: numpy reads a
    whole header (up to 4 GiB in format 2.0) before applying its own limit to it."""
    version = np.lib.format.read_magic(fp)
    width = 2 if version == (1, 0) else 4
    length_bytes = fp.read(width)
    if len(length_bytes) != width:
        raise ValueError("the .npy header ends before its length")
    length = int.from_bytes(length_bytes, "little")
    if length > MAX_NPY_HEADER:
        raise ValueError(
            f"an .npy header of {length} bytes, over numpy's limit of {MAX_NPY_HEADER}"
        )
    header = io.BytesIO(length_bytes + fp.read(length))
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(header)
    return np.lib.format.read_array_header_2_0(header)


def _npy_member(fp: io.IOBase, size: int, source: str) -> Any:
    """One ``.npy`` member of ``size`` bytes: its array, or its pickle safely unpickled."""
    shape, fortran, dtype = read_npy_header(fp)
    if dtype.hasobject:
        return _unpickle(fp, source)
    count = math.prod(shape)
    if count * dtype.itemsize > size:  # a damaged header: never allocate what is not there
        raise BadInputError(f"{source}: truncated array (header says {shape} {dtype})")
    array = np.empty(count, dtype=dtype)
    view, done = memoryview(array).cast("B"), 0
    while done < len(view):
        n = fp.readinto(view[done:])
        if not n:
            raise BadInputError(f"{source}: truncated array")
        done += n
    return array.reshape(shape, order="F" if fortran else "C")


def load_npz(path: str | Path, keys: Collection[str] | None = None) -> dict[str, Any]:
    """The members of an ``.npz`` (all, or those in ``keys``) as arrays; object members
    are unpickled safely.

    Raises :class:`BadInputError` naming the file (and member) when it is missing,
    truncated or not an npz, and :class:`UnsafePickleError` for a crafted pickle.
    """
    path = Path(path)
    out: dict[str, Any] = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                key = info.filename.removesuffix(".npy")
                if key == info.filename or (keys is not None and key not in keys):
                    continue
                with archive.open(info) as fp:
                    out[key] = _npy_member(fp, info.file_size, f"{path} [{key}]")
    except BadInputError:
        raise
    except FileNotFoundError:
        raise BadInputError(f"{path}: no such file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise BadInputError(f"{path}: truncated or not an npz file ({err})") from None
    return out
