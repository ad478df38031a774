"""A restricted unpickler for ScenarioNet / MetaDrive scene pickles, which are untrusted input.

`pickle.load` runs whatever callable a file names, so a hostile "scene" can execute code. `safe_loads` resolves
only an allowlist of globals that build plain data: numpy arrays, scalars and dtypes (under both the numpy 1
`numpy.core.*` and the numpy 2 `numpy._core.*` module paths, so files from either version load under either),
the builtin containers and scalars pickle cannot write inline, and the standard library's dict types. Any other
global raises `PickleRefusedError` naming the file and the `module.name`, before anything is called.

Three allowed callables are narrowed further, because their general form is not harmless:
`_codecs.encode` (protocol-2 bytes) accepts only latin-1, and `bytearray` / `bytes` refuse an integer
argument (which would allocate that many bytes).
"""

from __future__ import annotations

import _compat_pickle
import builtins
import codecs
import collections
import importlib
import io
import pickle
from collections.abc import Callable

import numpy as np

from catbench.scenario.types import ScenarioError

MAX_PROTOCOL = pickle.HIGHEST_PROTOCOL


class PickleRefusedError(ScenarioError):
    """A pickle names a global outside the allowlist (it may try to run code)."""


def _numpy_core(name: str) -> object:
    """`numpy._core.<module>` on numpy 2, `numpy.core.<module>` on numpy 1 (no deprecation warning either way)."""
    try:
        return importlib.import_module(f"numpy._core.{name}")
    except ImportError:  # numpy < 1.26 has no numpy._core
        return importlib.import_module(f"numpy.core.{name}")


def _latin1_encode(obj: str, encoding: str = "utf-8", errors: str = "strict") -> bytes:
    """`_codecs.encode` as protocol 2 uses it for bytes: only latin-1 (other codecs reach compressors etc.)."""
    if not isinstance(obj, str) or codecs.lookup(encoding).name != "iso8859-1":
        raise pickle.UnpicklingError(f"_codecs.encode is allowed only on str with latin-1, got {encoding!r}")
    return codecs.encode(obj, "latin-1", errors)


def _no_int_size(kind: type) -> Callable[..., object]:
    def build(*args: object) -> object:
        if args and isinstance(args[0], int):
            raise pickle.UnpicklingError(f"{kind.__name__}(int) is refused (it allocates memory of that size)")
        return kind(*args)

    return build


def _allowlist() -> dict[tuple[str, str], object]:
    multiarray = _numpy_core("multiarray")
    numeric = _numpy_core("numeric")
    numpy_core_globals = {
        ("multiarray", "_reconstruct"): multiarray._reconstruct,  # type: ignore[attr-defined]
        ("multiarray", "scalar"): multiarray.scalar,  # type: ignore[attr-defined]
        ("numeric", "_frombuffer"): numeric._frombuffer,  # type: ignore[attr-defined]
    }
    allowed: dict[tuple[str, str], object] = {}
    for package in ("numpy.core", "numpy._core"):
        for (module, name), obj in numpy_core_globals.items():
            allowed[(f"{package}.{module}", name)] = obj
    allowed[("numpy", "ndarray")] = np.ndarray
    allowed[("numpy", "dtype")] = np.dtype
    # numpy 2 pickles a dtype *class* as numpy.dtypes.<Name>DType; each is a dtype subclass and builds a dtype.
    for name in dir(np.dtypes):
        cls = getattr(np.dtypes, name)
        if isinstance(cls, type) and issubclass(cls, np.dtype):
            allowed[("numpy.dtypes", name)] = cls
    # Plain types: pickle writes most of them inline, but names them as e.g. a defaultdict's factory.
    for name in ("set", "frozenset", "complex", "int", "float", "str", "bool", "list", "dict", "tuple"):
        allowed[("builtins", name)] = getattr(builtins, name)
    allowed[("builtins", "bytearray")] = _no_int_size(bytearray)
    allowed[("builtins", "bytes")] = _no_int_size(bytes)
    allowed[("_codecs", "encode")] = _latin1_encode
    allowed[("collections", "OrderedDict")] = collections.OrderedDict
    allowed[("collections", "defaultdict")] = collections.defaultdict
    return allowed


ALLOWED_GLOBALS = _allowlist()
"""(module, name) -> the object it resolves to; the only globals a scene pickle may name."""


class RestrictedUnpickler(pickle.Unpickler):
    """A `pickle.Unpickler` whose `find_class` resolves only `ALLOWED_GLOBALS`; `origin` names the file in errors."""

    def __init__(self, file: io.BufferedIOBase, origin: str):
        super().__init__(file, fix_imports=False)
        self.origin = origin

    def find_class(self, module: str, name: str) -> object:
        # Protocol-2 pickles name Python 2 modules (`__builtin__.long` for int); map them as pickle itself does.
        module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        try:
            return ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise PickleRefusedError(
                f"{self.origin}: refused global {module}.{name} (not on the allowlist of data types; "
                "the file may try to run code)"
            ) from None

    def persistent_load(self, pid: object) -> object:
        raise PickleRefusedError(f"{self.origin}: refused persistent id {pid!r}")


def safe_loads(data: bytes, origin: str = "<bytes>") -> object:
    """Unpickle `data` allowing only `ALLOWED_GLOBALS`.

    Raises:
      PickleRefusedError: the pickle names a global outside the allowlist.
      ScenarioError: the data is not a pickle of protocol 2..5, or it is truncated or corrupt.
    """
    if len(data) < 2 or data[0] != pickle.PROTO[0] or not 2 <= data[1] <= MAX_PROTOCOL:
        head = data[:8]
        raise ScenarioError(f"{origin}: not a pickle of protocol 2..{MAX_PROTOCOL} (starts with {head!r})")
    try:
        return RestrictedUnpickler(io.BytesIO(data), origin).load()
    except PickleRefusedError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, KeyError, IndexError, AttributeError) as err:
        if isinstance(err, EOFError) or "truncated" in str(err):
            raise ScenarioError(f"{origin}: truncated pickle (data ends before its STOP opcode)") from None
        raise ScenarioError(f"{origin}: corrupt pickle ({type(err).__name__}: {err})") from None
    except MemoryError:
        raise ScenarioError(f"{origin}: corrupt pickle (it asks for more memory than there is)") from None


def safe_load(path: str, data: bytes | None = None) -> object:
    """Unpickle the file at `path` (or its already-read `data`) with `safe_loads`."""
    if data is None:
        with open(path, "rb") as handle:
            data = handle.read()
    return safe_loads(data, origin=str(path))
