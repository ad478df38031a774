"""Running independent per-scene units in this process, a local process pool, or on a Ray cluster.

`run_units(executor, fn, units, setup=..., setup_args=...)` calls `fn(state, unit)` for every unit, where `state =
setup(*setup_args)` is built once per worker process (a bank, an env, generators), and yields an `Outcome` per unit
as it finishes (in completion order, not submission order: callers key results by the unit). A unit's result is
the same on every executor because it depends on the unit alone (every per-scene seed comes from the run's seed and
the scene id, `catbench.adversary.loop`), so `--executor ray` writes the rows `--executor local` writes.

Failures: an exception raised by `fn` is that unit's `Outcome.error` (the rest keep running; the caller reports
it and a rerun retries it); on Ray a worker process that dies (out of memory, a lost node) is retried
`Executor.retries` times before its unit fails. At most `2 x workers` units are in flight, so the driver holds a
bounded number of results however many units there are.

Ray is optional (`pip install 'catbench[ray]'`): `--executor ray` without it is a one-line error. Without an address
a local Ray instance with `workers` CPUs is started (and shut down afterwards); with one (`--address ADDR`, or
`$RAY_ADDRESS`) the units go to that cluster, whose nodes must see the bank and the output folder at the same paths
(docs/scale.md).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from catbench.errors import CatbenchError

EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class Executor:
    """Where units run: `kind` "local" (`workers` = 1: this process; more: spawned processes) or "ray" (`workers`
    CPUs of a local instance, or the cluster at `address`); `retries`: Ray's retries of a unit whose worker died."""

    kind: str = "local"
    workers: int = 1
    address: str | None = None
    retries: int = 3

    def validate(self) -> Executor:
        if self.kind not in EXECUTORS:
            raise CatbenchError(f"--executor: {self.kind!r} is not one of {', '.join(EXECUTORS)}")
        if self.workers < 1:
            raise CatbenchError(f"--workers: must be >= 1, got {self.workers}")
        if self.address is not None and self.kind != "ray":
            raise CatbenchError("--address: only with --executor ray")
        return self


@dataclass(frozen=True)
class Outcome:
    """One unit's result (`value`) or the reason it failed (`error`: a `CatbenchError`'s message, else
    "ExceptionType: message")."""

    unit: Any
    value: Any = None
    error: str | None = None


def require_ray():
    """The `ray` module, or a one-line error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise CatbenchError("--executor ray: ray is not installed (pip install 'catbench[ray]')") from None
    return ray


@contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator[Any]:
    """Ray, initialised: an instance already running in this process is used as it is; else the cluster at
    `address` (or `$RAY_ADDRESS`) is joined, else a local instance of `num_cpus` CPUs started, whose workers import
    the catbench this process imported. Whatever this call started it shuts down."""
    ray = require_ray()
    started = not ray.is_initialized()
    if started:
        address = address or os.environ.get("RAY_ADDRESS")
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            root = str(Path(__file__).resolve().parents[2])
            path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                     runtime_env={"env_vars": {"PYTHONPATH": path}})  # fmt: skip
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _error(err: BaseException) -> str:
    """A `CatbenchError`'s one-line message as it is (the project's reported errors), anything else with its type."""
    return str(err) if isinstance(err, CatbenchError) else f"{type(err).__name__}: {err}"


def _call(fn: Callable[[Any, Any], Any], state: Any, unit: Any) -> Outcome:
    try:
        return Outcome(unit, fn(state, unit))
    except Exception as err:  # a unit's failure is reported, the others keep running
        if not isinstance(err, CatbenchError):
            traceback.print_exc()
        return Outcome(unit, error=_error(err))


_STATE: dict[str, Any] = {}
"""The worker process's state, keyed by the `run_units` call that built it (one at a time)."""


def _worker_state(token: str, setup: Callable[..., Any] | None, setup_args: tuple) -> Any:
    if token not in _STATE:
        _STATE.clear()
        _STATE[token] = setup(*setup_args) if setup is not None else None
    return _STATE[token]


def _pool_init(token: str, setup: Callable[..., Any] | None, setup_args: tuple) -> None:
    _worker_state(token, setup, setup_args)


def _pool_call(token: str, fn: Callable[[Any, Any], Any], unit: Any) -> Outcome:
    return _call(fn, _STATE[token], unit)


def _ray_call(context: tuple, fn: Callable[[Any, Any], Any], unit: Any) -> Outcome:
    """A Ray task: `context` = (token, setup, setup_args), stored once in the object store."""
    return _call(fn, _worker_state(*context), unit)


def run_units(
    executor: Executor,
    fn: Callable[[Any, Any], Any],
    units: Iterable[Any],
    setup: Callable[..., Any] | None = None,
    setup_args: tuple = (),
) -> Iterator[Outcome]:
    """`fn(state, unit)` for every unit on `executor`, an `Outcome` per unit as it finishes (module docstring).
    `fn`, `setup` and their arguments must be picklable (module-level functions) for any executor but one local
    worker. Closing the iterator early (an error in the caller, Ctrl-C) drops the units not started."""
    executor = executor.validate()
    token = uuid.uuid4().hex
    if executor.kind == "ray":
        yield from _run_ray(executor, token, fn, units, setup, setup_args)
    elif executor.workers == 1:
        state = _worker_state(token, setup, setup_args)
        try:
            for unit in units:
                yield _call(fn, state, unit)
        finally:
            _STATE.pop(token, None)
    else:
        yield from _run_pool(executor, token, fn, units, setup, setup_args)


def _run_pool(executor: Executor, token: str, fn: Callable, units: Iterable[Any], setup: Callable | None,
              setup_args: tuple) -> Iterator[Outcome]:  # fmt: skip
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=executor.workers, mp_context=ctx, initializer=_pool_init,
                                initargs=(token, setup, setup_args)) as pool:  # fmt: skip
        pending: set[cf.Future] = set()
        try:
            for unit in units:
                pending.add(pool.submit(_pool_call, token, fn, unit))
                if len(pending) >= 2 * executor.workers:
                    finished, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                    yield from (f.result() for f in finished)
            for future in cf.as_completed(pending):
                yield future.result()
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def _run_ray(executor: Executor, token: str, fn: Callable, units: Iterable[Any], setup: Callable | None,
             setup_args: tuple) -> Iterator[Outcome]:  # fmt: skip
    with ray_session(executor.address, executor.workers) as ray:
        task = ray.remote(num_cpus=1, max_retries=executor.retries, retry_exceptions=False)(_ray_call)
        context = ray.put((token, setup, setup_args))
        in_flight = 2 * max(executor.workers, int(ray.cluster_resources().get("CPU", 1)))
        pending: dict[Any, Any] = {}

        def collect(refs: list) -> Iterator[Outcome]:
            for ref in refs:
                unit = pending.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as err:  # the worker died more often than `retries`
                    yield Outcome(unit, error=_error(err).splitlines()[0])

        try:
            for unit in units:
                pending[task.remote(context, fn, unit)] = unit
                if len(pending) >= in_flight:
                    done, _ = ray.wait(list(pending), num_returns=1)
                    yield from collect(done)
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                yield from collect(done)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)



def raise_failures(failed: Sequence[tuple[str, str]], n_units: int, what: str, kept: str | None = None) -> None:
    """Report the failed units ((where, error) pairs) of `n_units` after the others ran: one error as it is when
    every unit failed alike (the run's set-up, not a scene), else the count, where the finished ones are `kept` and
    the first three; nothing when none failed."""
    if not failed:
        return
    if len(failed) == n_units and len({error for _, error in failed}) == 1:
        raise CatbenchError(failed[0][1])
    note = f" (the others are kept in {kept}; a rerun retries them)" if kept else ""
    first = "; ".join(f"{where}: {error}" for where, error in failed[:3])
    raise CatbenchError(f"{len(failed)} of {n_units} {what}s failed{note}: {first}")


def run_all(executor: Executor, fn: Callable[[Any, Any], Any], units: Iterable[Any], what: str) -> list[Any]:
    """Every unit's value in the order of `units`, or a `CatbenchError` naming the failed ones (for work that is
    only whole with every unit: the shards of one bank)."""
    units = list(units)
    values: dict[int, Any] = {}
    failed = []
    for outcome in run_units(executor, _indexed(fn), list(enumerate(units))):
        if outcome.error is None:
            values[outcome.unit[0]] = outcome.value
        else:
            failed.append((f"{what} {outcome.unit[0]}", outcome.error))
    raise_failures(failed, len(units), what)
    return [values[k] for k in range(len(units))]


@dataclass(frozen=True)
class _indexed:
    """`fn` over (position, unit) pairs, so that `run_all` can order results (picklable: a dataclass)."""

    fn: Callable[[Any, Any], Any]

    def __call__(self, state: Any, item: tuple[int, Any]) -> Any:
        return self.fn(state, item[1])
