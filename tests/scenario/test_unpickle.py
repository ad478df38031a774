"""The restricted unpickler: plain data of numpy 1 and 2 loads, anything that could run code is refused unrun."""

from __future__ import annotations

import collections
import os
import pickle
import subprocess

import numpy as np
import pytest

from catbench.scenario.types import ScenarioError
from catbench.scenario.unpickle import ALLOWED_GLOBALS, PickleRefusedError, safe_load, safe_loads

PROTOCOLS = range(2, pickle.HIGHEST_PROTOCOL + 1)


def data_record() -> dict:
    counts = collections.defaultdict(int)
    counts["VEHICLE"] += 3
    return {
        "f32": np.arange(6, dtype=np.float32).reshape(3, 2),
        "bool": np.array([True, False]),
        "str_array": np.array(["a", "bc"]),
        "object_array": np.array([1, "x", None], dtype=object),
        "scalars": (np.float32(1.5), np.int64(-3), np.bool_(True), np.str_("s")),
        "dtype": np.dtype("float32"),
        "dtype_class": type(np.dtype("float32")),  # numpy 2 writes numpy.dtypes.Float32DType
        "set": {"VEHICLE", "PEDESTRIAN"},
        "frozenset": frozenset([1, 2]),
        "complex": 1 + 2j,
        "bytearray": bytearray(b"\x00\xff"),
        "bytes": b"\x00\x80\xff",
        "empty_bytes": b"",
        "ordered": collections.OrderedDict(b=1, a=2),
        "counts": counts,
        "int": 2**80,
        "nested": [None, 1.0, "u", (1, 2)],
    }


def assert_same(a: object, b: object) -> None:
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, dict):
        assert type(a) is type(b) and list(a) == list(b)
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    else:
        assert type(a) is type(b) and a == b


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_plain_data_round_trips_under_every_protocol(protocol):
    record = data_record()
    assert_same(record, safe_loads(pickle.dumps(record, protocol=protocol)))


def test_numpy1_module_paths_load():
    record = data_record()
    numpy1 = pickle.dumps(record, protocol=2).replace(b"cnumpy._core.", b"cnumpy.core.")
    assert b"cnumpy.core.multiarray\n_reconstruct" in numpy1
    assert_same(record, safe_loads(numpy1))


def test_allowlist_covers_both_numpy_paths():
    for module in ("numpy.core.multiarray", "numpy._core.multiarray"):
        assert (module, "_reconstruct") in ALLOWED_GLOBALS and (module, "scalar") in ALLOWED_GLOBALS
    assert ("numpy.core.numeric", "_frombuffer") in ALLOWED_GLOBALS  # protocol 5 arrays
    assert ("numpy.dtypes", "Float32DType") in ALLOWED_GLOBALS


class RunsCode:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class Popen:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (subprocess.Popen, (["touch", self.marker],))


class Evals:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (eval, (f"open({self.marker!r}, 'w')",))


@pytest.mark.parametrize("protocol", PROTOCOLS)
@pytest.mark.parametrize(
    ("cls", "global_name"),
    [(RunsCode, "posix.system"), (Popen, "subprocess.Popen"), (Evals, "builtins.eval")],
)
def test_code_running_pickles_are_refused_and_nothing_runs(tmp_path, protocol, cls, global_name):
    marker = tmp_path / "marker"
    data = pickle.dumps({"id": "x", "tracks": {"1": cls(marker)}}, protocol=protocol)
    with pytest.raises(PickleRefusedError) as err:
        safe_loads(data, "evil.pkl")
    assert str(err.value).startswith(f"evil.pkl: refused global {global_name} ")
    assert not marker.exists()
    with pytest.raises(PickleRefusedError):  # the refusal does not depend on the object being reached first
        safe_loads(pickle.dumps([np.zeros(3), cls(marker)], protocol=protocol), "evil.pkl")
    assert not marker.exists()


def test_numpy_functions_outside_the_allowlist_are_refused():
    hostile = b"\x80\x02cnumpy\nload\nX\x08\x00\x00\x00/etc/pwd\x85R."
    with pytest.raises(PickleRefusedError, match="refused global numpy.load"):
        safe_loads(hostile, "np.pkl")


def test_narrowed_callables():
    codec = b"\x80\x02c_codecs\nencode\nX\x03\x00\x00\x00abcX\x04\x00\x00\x00zlib\x86R."
    with pytest.raises(ScenarioError, match="only on str with latin-1"):
        safe_loads(codec)
    huge = b"\x80\x02cbuiltins\nbytearray\nJ\x00\x00\x00\x7f\x85R."  # bytearray(2_130_706_432): 2 GB
    with pytest.raises(ScenarioError, match=r"bytearray\(int\) is refused"):
        safe_loads(huge)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "not a pickle"),
        (b"hello world", "not a pickle"),
        (b"(lp0\nI1\na.", "not a pickle"),  # protocol 0
        (b"\x80\x09junk", "not a pickle"),  # unknown protocol
        (pickle.dumps(list(range(100)), protocol=4)[:40], "truncated pickle"),
        (b"\x80\x04\x95\x04\x00\x00\x00\x00\x00\x00\x00\xff\xff\xff.", "corrupt pickle"),
    ],
)
def test_non_pickle_and_broken_input(data, message):
    with pytest.raises(ScenarioError) as err:
        safe_loads(data, "bad.pkl")
    assert str(err.value).startswith(f"bad.pkl: {message}")
    assert not isinstance(err.value, PickleRefusedError)


def test_safe_load_reads_a_file_and_names_it(tmp_path):
    path = tmp_path / "x.pkl"
    path.write_bytes(pickle.dumps(RunsCode(tmp_path / "m")))
    with pytest.raises(PickleRefusedError, match=f"^{path}: refused global posix.system"):
        safe_load(str(path))
    path.write_bytes(pickle.dumps({"a": np.ones(2)}))
    assert_same({"a": np.ones(2)}, safe_load(str(path)))
