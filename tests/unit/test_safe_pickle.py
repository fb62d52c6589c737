"""The allow-list unpickler: plain data in, anything that calls code refused before it runs."""

import collections
import os
import pickle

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
