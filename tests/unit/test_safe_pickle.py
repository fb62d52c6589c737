"""The allow-list unpickler: plain data in, anything that calls code refused before it runs."""

import collections
import io
import os
import pickle
import zipfile

import numpy as np
import pytest

from posegpt.data.safe_pickle import UnsafePickleError, load_npz, load_pickle
from posegpt.errors import BadInputError


class Command:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (os.system, (f"touch {self.target}",))


class Opener:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (open, (str(self.target), "w"))


DATA = {
    "poses": [np.arange(12, dtype=np.float32).reshape(4, 3), np.zeros((0, 72))],
    "y": [np.int64(3), 4, 5.5, True, None],
    "nested": {"a": ("x", b"raw", {1, 2}, frozenset({3}), complex(1, 2))},
    "ordered": collections.OrderedDict(k=1),
    "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
}


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_plain_containers_and_arrays_load_with_every_protocol(tmp_path, protocol):
    path = tmp_path / "data.pkl"
    path.write_bytes(pickle.dumps(DATA, protocol=protocol))
    got = load_pickle(path)
    assert got["y"] == DATA["y"] and got["nested"] == DATA["nested"] and got["ordered"] == {"k": 1}
    for a, b in zip(got["poses"], DATA["poses"], strict=True):
        assert np.array_equal(a, b) and a.dtype == b.dtype
    assert np.array_equal(got["fortran"], DATA["fortran"])


@pytest.mark.parametrize("payload", [Command, Opener])
def test_a_pickle_that_calls_code_is_refused_and_runs_nothing(tmp_path, payload):
    target = tmp_path / "created"
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"poses": [np.zeros(3)], "y": [payload(target)]}))
    with pytest.raises(
        UnsafePickleError, match=r"evil.pkl: refused to unpickle (posix.system|io.open)"
    ):
        load_pickle(path)
    assert not target.exists()


def test_npz_object_members_unpickle_safely(tmp_path):
    body = np.empty((), dtype=object)
    body[()] = {"params": {"transl": np.ones((5, 3)), "fullpose": np.zeros((5, 165))}}
    np.savez(tmp_path / "seq.npz", body=body, framerate=np.array(120.0), big=np.zeros((10, 10475)))
    got = load_npz(tmp_path / "seq.npz", keys={"body", "framerate"})
    assert set(got) == {"body", "framerate"} and float(got["framerate"]) == 120.0
    assert np.array_equal(got["body"].item()["params"]["transl"], np.ones((5, 3)))
    assert load_npz(tmp_path / "seq.npz")["big"].shape == (10, 10475)
    evil = np.empty((), dtype=object)
    evil[()] = {"params": Command(tmp_path / "created")}
    np.savez(tmp_path / "evil.npz", body=evil)
    with pytest.raises(
        UnsafePickleError, match=r"evil.npz \[body\]: refused to unpickle posix.system"
    ):
        load_npz(tmp_path / "evil.npz")
    assert not (tmp_path / "created").exists()


def test_truncated_or_missing_files_are_named(tmp_path):
    path = tmp_path / "data.pkl"
    path.write_bytes(pickle.dumps(DATA)[:100])
    with pytest.raises(BadInputError, match="data.pkl: truncated or corrupt pickle"):
        load_pickle(path)
    with pytest.raises(BadInputError, match="nope.pkl: cannot read"):
        load_pickle(tmp_path / "nope.pkl")
    np.savez(tmp_path / "a.npz", x=np.zeros((100, 100)))
    (tmp_path / "a.npz").write_bytes((tmp_path / "a.npz").read_bytes()[:2000])
    with pytest.raises(BadInputError, match="a.npz: truncated or not an npz"):
        load_npz(tmp_path / "a.npz")
    with pytest.raises(BadInputError, match="nope.npz: no such file"):
        load_npz(tmp_path / "nope.npz")


class Crafted:
    """Pickles as ``func(*args)`` then BUILD with ``state``, the way numpy's objects do."""

    def __init__(self, func, args, state=None):
        self.reduced = (func, args) if state is None else (func, args, state)

    def __reduce__(self):
        return self.reduced


try:
    from numpy._core.multiarray import _reconstruct
except ImportError:  # numpy < 2
    from numpy.core.multiarray import _reconstruct

CRAFTED = {
    # a dtype state numpy never writes: the stock unpickler crashes the interpreter on it
    "dtype state": Crafted(np.dtype, ("i8", False, True), (3, "<", 20046, -1, -1, 0)),
    "dtype code": Crafted(np.dtype, ("M8[ns]", False, True)),
    "structured dtype": Crafted(
        np.dtype, ("V8", False, True), np.dtype([("a", "O")]).__reduce__()[2]
    ),
    # raw bytes as the pointers of an object array
    "object array from bytes": Crafted(
        _reconstruct, (np.ndarray, (0,), b"b"), (1, (2,), np.dtype("O"), False, b"A" * 16)
    ),
    "array data size": Crafted(
        _reconstruct, (np.ndarray, (0,), b"b"), (1, (100,), np.dtype("f8"), False, b"A" * 16)
    ),
    "placeholder shape": Crafted(_reconstruct, (np.ndarray, (10**12,), b"b")),
    "ndarray called": Crafted(np.ndarray, ((10**12,),)),
    "bytes of a size": Crafted(bytes, (10**12,)),
    "bytearray of a size": Crafted(bytearray, (10**12,)),
    "other codec": Crafted(__import__("_codecs").encode, ("x", "rot13")),
    "range": Crafted(range, (10**18,)),
    "state of a dict": Crafted(collections.OrderedDict, (), {"items": 1}),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_allowed_names_with_arguments_numpy_never_writes_are_refused(tmp_path, case):
    path = tmp_path / "crafted.pkl"
    path.write_bytes(pickle.dumps({"y": [CRAFTED[case]]}, protocol=2))
    with pytest.raises(UnsafePickleError, match=r"crafted.pkl: refused"):
        load_pickle(path)


def test_pickles_of_older_numpy_and_python_load(tmp_path):
    # numpy 1.x names its reconstructors numpy.core.*; Python 2's numpy wrote dtype(code, 0, 1)
    data = {"poses": [np.arange(6.0).reshape(2, 3)], "y": [np.int64(3)]}
    raw = pickle.dumps(data, protocol=2).replace(b"numpy._core", b"numpy.core")
    raw = raw.replace(b"\x89\x88\x87", b"K\x00K\x01\x87")  # (code, False, True) -> (code, 0, 1)
    assert b"numpy.core.multiarray" in raw and b"K\x00K\x01\x87" in raw
    path = tmp_path / "old.pkl"
    path.write_bytes(raw)
    got = load_pickle(path)
    assert np.array_equal(got["poses"][0], data["poses"][0]) and got["y"] == [3]


def test_sizes_claimed_by_a_damaged_file_are_never_allocated(tmp_path):
    path = tmp_path / "big.pkl"
    path.write_bytes(b"\x80\x05\x96" + (2**40).to_bytes(8, "little") + b"abc.")  # BYTEARRAY8
    with pytest.raises(BadInputError, match="big.pkl: truncated or corrupt pickle"):
        load_pickle(path)
    member = io.BytesIO()
    header = {"descr": "<f8", "fortran_order": False, "shape": (10**12,)}
    np.lib.format.write_array_header_1_0(member, header)
    with zipfile.ZipFile(tmp_path / "big.npz", "w") as archive:
        archive.writestr("x.npy", member.getvalue() + bytes(32))
    with pytest.raises(BadInputError, match=r"big.npz \[x\]: truncated array"):
        load_npz(tmp_path / "big.npz")
