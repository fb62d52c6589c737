"""Reading the publishers' pickles (HumanAct12Poses, GRAB) without running their code.

A pickle is a program: unpickling it with the standard tools can call any importable
function, and a "mirror" of a dataset may be crafted to do so. :class:`SafeUnpickler`
resolves only an allow-list of globals, the ones plain containers and numpy arrays need
(numpy's array and scalar reconstructors, ``dtype``, ``set``, ``OrderedDict``, ...), and
refuses everything else before it is called, so a refused file has run nothing.
:func:`load_pickle` reads a ``.pkl``; :func:`load_npz` reads an ``.npz`` whose object
members (GRAB's nested dicts) are pickles, with the same allow-list.
"""

from __future__ import annotations

import collections
import io
import pickle
import zipfile
from collections.abc import Collection
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from posegpt.errors import BadInputError


class UnsafePickleError(BadInputError):
    """A pickle asked for a global outside the allow-list (it would have run code)."""


@cache
def _allowed() -> dict[tuple[str, str], Any]:
    """(module, name) -> object for every global a pickle of plain data may name."""
    try:
        from numpy._core import multiarray, numeric
    except ImportError:  # numpy < 2
        from numpy.core import multiarray, numeric
    numpy_globals = {
        "multiarray._reconstruct": multiarray._reconstruct,
        "multiarray.scalar": multiarray.scalar,
        "numeric._frombuffer": numeric._frombuffer,
    }
    table: dict[tuple[str, str], Any] = {
        ("numpy", "ndarray"): np.ndarray,
        ("numpy", "dtype"): np.dtype,
        ("collections", "OrderedDict"): collections.OrderedDict,
        ("_codecs", "encode"): __import__("_codecs").encode,  # bytes in protocol-2 pickles
    }
    for core in ("numpy.core", "numpy._core"):
        for key, obj in numpy_globals.items():
            module, name = key.split(".")
            table[(f"{core}.{module}", name)] = obj
    for builtins_name in ("builtins", "__builtin__"):
        for obj in (set, frozenset, complex, bytes, bytearray, slice, range):
            table[(builtins_name, obj.__name__)] = obj
    return table


class SafeUnpickler(pickle.Unpickler):
    """An unpickler that builds plain containers and numpy arrays and nothing else."""

    def __init__(self, file: io.IOBase, source: str) -> None:
        super().__init__(file, encoding="latin1")
        self.source = source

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


def _unpickle(file: io.IOBase, source: str) -> Any:
    try:
        return SafeUnpickler(file, source).load()
    except UnsafePickleError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as err:
        raise BadInputError(f"{source}: truncated or corrupt pickle ({err})") from None


def load_pickle(path: str | Path) -> Any:
    """Unpickle a file with :class:`SafeUnpickler`; errors name the file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return _unpickle(f, str(path))
    except OSError as err:
        raise BadInputError(f"{path}: cannot read ({err.strerror or err})") from None


def _npy_member(fp: io.IOBase, source: str) -> Any:
    version = np.lib.format.read_magic(fp)
    read_header = (
        np.lib.format.read_array_header_1_0
        if version == (1, 0)
        else np.lib.format.read_array_header_2_0
    )
    shape, fortran, dtype = read_header(fp)
    if dtype.hasobject:
        return _unpickle(fp, source)
    array = np.empty(int(np.prod(shape)), dtype=dtype)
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
                    out[key] = _npy_member(fp, f"{path} [{key}]")
    except BadInputError:
        raise
    except FileNotFoundError:
        raise BadInputError(f"{path}: no such file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise BadInputError(f"{path}: truncated or not an npz file ({err})") from None
    return out
