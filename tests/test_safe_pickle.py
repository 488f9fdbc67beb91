"""s2contact.util.safe_pickle: untrusted pickles give back plain arrays or a clean Python exception, never
run code and never crash the process (the readers used to die with SIGSEGV on crafted dtypes)."""

from __future__ import annotations

import io
import json
import pickle
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
from _dataset_fixtures import write_perturbed_contactpose
from _mano_fixture import write_mano_fixture

from s2contact.hand.mano import load_mano_file
from s2contact.util import safe_pickle
from s2contact.util.safe_pickle import DisallowedGlobal, LoaderError, PickleTooLarge, safe_load

ROUND_TRIPS = [
    np.arange(6, dtype="<f4").reshape(2, 3),
    np.asfortranarray(np.arange(6.0).reshape(2, 3)),
    np.arange(4, dtype=">i2"),
    np.array([True, False]),
    np.zeros((0, 3)),
    np.array(["ab", "c"]),
    np.complex64(1 + 2j),
    np.uint8(7),
]


@pytest.mark.parametrize("protocol", [0, 1, 2, 4, 5])
@pytest.mark.parametrize("value", ROUND_TRIPS, ids=lambda v: f"{type(v).__name__}-{v.dtype}-{np.shape(v)}")
def test_arrays_and_scalars_round_trip(value: np.ndarray, protocol: int) -> None:
    back = safe_load(io.BytesIO(pickle.dumps(value, protocol=protocol)), "mem")
    assert type(back) is type(value) and back.dtype == value.dtype and np.shape(back) == np.shape(value)
    np.testing.assert_array_equal(back, value)
    if isinstance(back, np.ndarray):
        assert back.flags.writeable and back.flags.f_contiguous == value.flags.f_contiguous


def test_containers_round_trip() -> None:
    value = {"a": [np.float64(3.5), (1, "x", b"raw")], "b": {1, 2}, "c": None}
    assert safe_load(io.BytesIO(pickle.dumps(value, protocol=2)), "mem") == value


def _object_over_bytes() -> bytes:
    """A structured array whose field claims the object dtype over raw bytes: NumPy's own
    unpickling reads 0x41414141... as an object pointer and the process dies."""
    a = np.zeros(2, dtype=[("a", "<i8")])
    a["a"] = 0x4141414141414141
    data = pickle.dumps(a, protocol=2)
    crafted = data.replace(b"X\x02\x00\x00\x00i8", b"X\x02\x00\x00\x00O8")
    assert crafted != data
    return crafted


def _short_buffer() -> bytes:
    data = pickle.dumps(np.arange(4, dtype="<f8"), protocol=2)
    return data.replace(b"\x04K\x85", b"\x04M\x00\x10\x85") if b"\x04K\x85" in data else data.replace(b"K\x04\x85", b"M\x00\x10\x85")


def _subclass() -> bytes:
    """An array pickled as NumPy's matrix subclass (crafted from an ndarray's pickle: making an
    np.matrix itself raises NumPy's PendingDeprecationWarning)."""
    data = pickle.dumps(np.array([[1.0]]), protocol=2)
    assert b"cnumpy\nndarray\n" in data
    return data.replace(b"cnumpy\nndarray\n", b"cnumpy\nmatrix\n")


@pytest.mark.parametrize(
    ("data", "error", "match"),
    [
        (pickle.dumps(np.array([1, "a"], dtype=object), protocol=2), ValueError, "dtype 'O8' is not read"),
        (pickle.dumps(np.zeros(2, dtype=[("a", "<i4")]), protocol=2), ValueError, "structured dtypes are not read"),
        (_object_over_bytes(), ValueError, "structured dtypes are not read"),
        (_short_buffer(), ValueError, r"needs \d+ bytes, the pickle has 32"),
        (_subclass(), DisallowedGlobal, r"numpy\.(matrixlib\.defmatrix\.)?matrix, which is not allowed"),
        (pickle.dumps(print, protocol=2), DisallowedGlobal, r"(__builtin__|builtins)\.print, which is not allowed"),
        (b"\x80\x02]q\x00(K\x01", ValueError, "truncated or corrupt"),
    ],
    ids=["object-array", "structured", "object-over-bytes", "short-buffer", "subclass", "function", "truncated"],
)
def test_crafted_pickles_are_refused(data: bytes, error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        safe_load(io.BytesIO(data), "crafted.pkl")


def test_a_sparse_matrix_with_out_of_range_indices_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """MANO's J_regressor with a crafted row index (SciPy's todense would write out of bounds)."""
    path = tmp_path / "MANO_RIGHT.pkl"
    real = scipy.sparse.csc_matrix

    def crafted(a: np.ndarray) -> scipy.sparse.csc_matrix:
        m = real(a)
        m.indices[0] = 10**6
        return m

    with monkeypatch.context() as patch:
        patch.setattr(scipy.sparse, "csc_matrix", crafted)
        write_mano_fixture(path)
    with pytest.raises(ValueError, match=r"'J_regressor': invalid sparse matrix"):
        load_mano_file(path)
    write_mano_fixture(path)
    assert load_mano_file(path)["J_regressor"].shape == (16, 778)


FUZZ = """
import json, sys, traceback
from pathlib import Path
from s2contact.data import build_dataset
from s2contact.data.real.common import load_pickle
from s2contact.hand.mano import load_mano_file
outcomes = []
for path in sorted(Path(sys.argv[1]).glob("*/*.pkl")):
    try:
        if path.parent.name == "mano":
            load_mano_file(path)
        elif path.parent.name == "raw":  # the generic reader, its result used as a caller would
            repr(load_pickle(path, "fuzzed pickle"))
        else:
            root = path.parent / path.stem
            root.mkdir()
            (root / "perturbed_contactpose_test.pkl").symlink_to(path)
            dataset = build_dataset("perturbed_contactpose", "test", root=root)
            [dataset[i] for i in range(len(dataset))]
        outcomes.append("ok")
    except Exception as err:  # what a caller sees; a crash would end the process instead
        outcomes.append(type(err).__name__)
print(json.dumps(outcomes))
"""


def _mutants(data: bytes, n: int, rng: np.random.Generator) -> list[bytes]:
    """Byte flips, truncations, duplicated and overwritten spans of a valid pickle."""
    out = []
    for _ in range(n):
        b = bytearray(data)
        kind = rng.integers(4)
        if kind == 0:
            for i in rng.integers(len(b), size=rng.integers(1, 9)):
                b[i] = int(rng.integers(256))
        elif kind == 1:
            b = b[: rng.integers(len(b))]
        elif kind == 2:
            i, j = sorted(rng.integers(len(b), size=2))
            b[i:i] = b[i : j + 1][:256]
        else:
            i = int(rng.integers(len(b)))
            b[i : i + 16] = rng.integers(256, size=16).astype(np.uint8).tobytes()
        out.append(bytes(b))
    return out


def test_fuzzed_pickles_never_crash_the_readers(tmp_path: Path) -> None:
    """150 mutants each of a MANO file and a Perturbed ContactPose pickle, 50 of a plain NumPy
    pickle and the crafted object-over-bytes array (it killed the old reader with SIGSEGV), read by
    the real loaders in a subprocess: each gives a result or a ValueError (the loaders' own, or one
    of the `LoaderError` family), and the process exits normally (a signal would leave a negative
    return code)."""
    mano = tmp_path / "MANO_RIGHT.pkl"
    write_mano_fixture(mano)
    perturbed = tmp_path / "perturbed.pkl"
    write_perturbed_contactpose(perturbed, mano, vertex_counts=(200,), per_grasp=1)
    raw = tmp_path / "raw.pkl"
    raw.write_bytes(pickle.dumps({"a": np.arange(100.0), "b": [np.int64(3), "s"], "c": np.eye(3, dtype="<f4")}, protocol=2))
    rng = np.random.default_rng(0)
    for name, source, n in (("mano", mano, 150), ("perturbed", perturbed, 150), ("raw", raw, 50)):
        (tmp_path / "fuzz" / name).mkdir(parents=True)
        for i, data in enumerate(_mutants(source.read_bytes(), n, rng)):
            (tmp_path / "fuzz" / name / f"{i:03d}.pkl").write_bytes(data)
    (tmp_path / "fuzz" / "raw" / "crafted.pkl").write_bytes(_object_over_bytes())  # killed the process before
    proc = subprocess.run([sys.executable, "-c", FUZZ, str(tmp_path / "fuzz")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"reader process ended with {proc.returncode}: {proc.stderr[-2000:]}"
    outcomes = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(outcomes) == 351 and outcomes[-1] == "LoaderError"  # raw/crafted.pkl sorts last
    assert set(outcomes) <= {"ok", "ValueError", "LoaderError", "DisallowedGlobal", "PickleTooLarge"}, sorted(set(outcomes))
    assert len(outcomes) - outcomes.count("ok") > 100  # the mutations do break most files


# ------------------------------------------------------------------ memory bounds
GiB = 2**30


def _reduce(*parts: bytes) -> bytes:
    return b"\x80\x02" + b"".join(parts) + b"."


def _int(n: int) -> bytes:
    return b"J" + struct.pack("<i", n) if n < 2**31 else b"\x8a\x05" + n.to_bytes(5, "little")


def _bombs() -> dict[str, bytes]:
    """Small pickles that asked the old reader for gigabytes, each named by its trick."""
    hexed = b"c_codecs\nencode\nX\x02\x00\x00\x00abX\x06\x00\x00\x00latin1\x86R"
    for _ in range(29):  # each hex round doubles: 2 bytes -> 2**30
        hexed = b"c_codecs\nencode\n" + hexed + b"X\x03\x00\x00\x00hex\x86R"
    # (x, x) nested 23 deep, each level from the memo: 2**23 leaves when expanded
    shared = b"N\x94" + b"".join(b"h" + bytes([i]) + b"h" + bytes([i]) + b"\x86\x94" for i in range(23))
    n_calls = 20_000  # bytearray(N) over and over from the memo, N below the file's size
    repeat = b"c__builtin__\nbytearray\n\x94(" + _int(100_000) + b"t\x94]\x94(" + b"h\x00h\x01R" * n_calls + b"e"
    return {
        "bytearray": _reduce(b"c__builtin__\nbytearray\n", _int(GiB), b"\x85R"),
        "bytes": _reduce(b"c__builtin__\nbytes\n", _int(GiB), b"\x85R"),
        "reconstructor": _reduce(b"ccopy_reg\n_reconstructor\nc__builtin__\nbytearray\nc__builtin__\nbytearray\n", _int(GiB), b"\x87R"),
        "bytearray8": b"\x80\x05\x96" + struct.pack("<Q", GiB) + b"ab.",
        "ndarray": pickle.dumps(np.zeros(4), protocol=2).replace(b"K\x04\x85", b"M\x00\x80M\x00\x80\x86"),
        "hex-codec": _reduce(hexed),
        "repeat": b"\x80\x04" + repeat + b".",
        "memo-index": b"\x80\x02K\x01r" + struct.pack("<I", 10**8) + b".",  # loads: 1
        "shared-list": b"\x80\x04" + shared + b".",  # loads: 23 nested pairs, not 2**23 copies
    }


MEMORY = """
import json, resource, sys, tracemalloc
from pathlib import Path
from s2contact.data.real.common import load_pickle
from s2contact.util.safe_pickle import dense, safe_load
def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
base, out = rss(), {}
for path in sorted(Path(sys.argv[1]).glob("*.pkl")):
    tracemalloc.start()
    try:
        if path.stem == "sparse":
            with path.open("rb") as f:
                dense(safe_load(f, path, sparse=True), str(path))
        else:
            load_pickle(path, "bomb")
        outcome = "loaded"
    except Exception as err:
        outcome = f"{type(err).__name__}: {err}"
    out[path.stem] = (outcome, tracemalloc.get_traced_memory()[1], path.stat().st_size)
    tracemalloc.stop()
print(json.dumps({"cases": out, "rss": rss() - base}))
"""


def test_small_pickles_cannot_allocate_more_than_they_hold(tmp_path: Path) -> None:
    """Each trick that made a few bytes allocate gigabytes (a bytearray or bytes of 2**30, the same
    through copyreg's reconstructor or the BYTEARRAY8 opcode, an array shape of 8 GB, a codec chain
    doubling two bytes 29 times, a bytearray made 20,000 times from the memo, a sparse matrix of
    10**8 zeros densified, a memo index of 10**8 and one list shared 2**23 ways) is refused with the
    file named, or read at its own size, in a fresh process whose peak memory is measured: Python's
    and NumPy's allocations (tracemalloc) and the process's resident peak each stay under 200 MB."""
    bombs = {**_bombs(), "sparse": pickle.dumps(scipy.sparse.csc_matrix((10**4, 10**4)), protocol=2)}
    for name, data in bombs.items():
        (tmp_path / f"{name}.pkl").write_bytes(data)
    assert len(bombs["bytearray"]) < 60
    proc = subprocess.run([sys.executable, "-c", MEMORY, str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    for name, (outcome, peak, size) in report["cases"].items():
        assert peak < 200e6, f"{name}: {peak / 1e6:.0f} MB traced for a {size}-byte pickle ({outcome})"
        if name in ("memo-index", "shared-list"):
            assert outcome == "loaded", (name, outcome)
        else:
            assert outcome.startswith(("PickleTooLarge", "LoaderError")) and f"{name}.pkl" in outcome, (name, outcome)
    for name in ("bytearray", "bytes", "bytearray8", "repeat", "sparse"):
        assert report["cases"][name][0].startswith("PickleTooLarge: "), report["cases"][name]
    assert "a bytearray of 1073741824 bytes, more than the 33 bytes the file holds" in report["cases"]["bytearray"][0]
    assert report["rss"] < 200e6, f"resident peak grew by {report['rss'] / 1e6:.0f} MB"


@pytest.mark.parametrize("protocol", [0, 1, 2, 3, 4, 5])
def test_bytes_and_bytearrays_round_trip(protocol: int) -> None:
    """The bounded bytes / bytearray constructors still read what every protocol writes."""
    value = [b"", b"\x00\xffraw", bytearray(b"\x00\xffbuf"), bytearray()]
    back = safe_load(io.BytesIO(pickle.dumps(value, protocol=protocol)), "mem")
    assert back == value and [type(v) for v in back] == [bytes, bytes, bytearray, bytearray]


def test_loader_errors_are_one_value_error_family() -> None:
    """A disallowed global and a size refusal are both `LoaderError`s, hence ValueErrors: the
    sweep's ``--data`` pre-check, which catches ValueError, sees them (it missed DisallowedGlobal)."""
    assert issubclass(DisallowedGlobal, LoaderError) and issubclass(PickleTooLarge, LoaderError) and issubclass(LoaderError, ValueError)
    for data in (pickle.dumps(print, protocol=2), _bombs()["bytearray"], b"\x80\x02]q\x00(K\x01"):
        with pytest.raises(LoaderError, match=r"^crafted\.pkl: "):
            safe_load(io.BytesIO(data), "crafted.pkl")


def test_state_is_never_set_on_an_allowed_class() -> None:
    """BUILD with slot state on a class would patch it for every later load in the process."""
    data = b"\x80\x02cnumpy\nndarray\nN}X\x07\x00\x00\x00patchedK\x01s\x86b."
    with pytest.raises(LoaderError, match="sets state on .*only objects take state"):
        safe_load(io.BytesIO(data), "crafted.pkl")
    assert not hasattr(safe_pickle._NDArray, "patched")
