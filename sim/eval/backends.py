"""Where trials run: a local process pool or a Ray cluster, behind one small protocol.

A backend receives a `Job` (the scenarios, the run spec and the loaded memory bank) once per sweep
and runs batches of trial tasks on its workers. `run_tasks` is the one driver loop over either
backend: it sizes batches from measured trial times, streams outcomes as batches finish, and owns
the retries, so a trial that raises or whose worker dies gets the same bounded number of attempts on
both backends before it is reported failed with its reason. Trial seeds come from the tasks, so
where and in which order a trial runs never changes its result.

Ray is optional (`pip install 'memoguard[ray]'`) and imported only when a Ray backend is made.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import re
import signal
import socket
import threading
import time
import traceback
from collections import deque
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection, wait as wait_ready
from multiprocessing.process import BaseProcess
from multiprocessing.reduction import ForkingPickler
from types import MappingProxyType
from typing import Any, Callable, ClassVar, ContextManager, Iterator, Protocol, Sequence

from memoguard.errors import MemoGuardError
from memoguard.memory import MemoryBank
from memoguard.policies import Policy, Runtime, make_policy
from memoguard.records import TrialResult
from memoguard.sim.eval.forced import ForcedReuse
from memoguard.sim.worlds.runner import run_episode
from memoguard.sim.scenarios.scenario import Scenario
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world

RAY_INSTALL_HINT = "pip install 'memoguard[ray]'"
RAY_PROBE_TIMEOUT_S = 10.0
"""Bound on resolving and reaching a cluster address before Ray is asked to connect (Ray's own connect
to a GCS that is not there retries for ever; the `ray://` client gives up after about 30 s)."""
DEFAULT_RETRIES = 2
"""Attempts after the first for a trial that raised or was lost with its worker."""
BATCH_TARGET_S = 0.25
"""Work per batch: long enough to amortise a pipe round trip or a Ray task, short enough to balance
the tail of a sweep and to lose little when a worker dies."""
MAX_BATCH = 256


@dataclass(frozen=True)
class TrialTask:
    scenario_index: int
    policy: str
    trial: int
    seed: int
    forced: tuple[int, str] | None = None
    """(step, memory id): a counterfactual replay that reuses the memory the contracts reject at that
    step (`sim.eval.forced.ForcedReuse`); None: the policy as it is."""


@dataclass(frozen=True)
class Job:
    """What every worker needs, shipped to each worker once per sweep rather than once per trial."""

    scenarios: tuple[Scenario, ...]
    spec: RunSpec
    bank: MemoryBank | None
    emit: Callable[[TrialResult], Any]
    """What a worker sends back for a finished trial (e.g. its results.jsonl line); a module-level
    function, so it pickles by reference."""
    observe: Callable[[Scenario, TrialTask], ContextManager[Any]] | None = None
    """Per trial, a context manager giving an episode observer or None (e.g. a Rerun recorder)."""


Batch = tuple[tuple[int, TrialTask], ...]
"""Trial tasks with their index in the sweep."""


@dataclass(frozen=True)
class Done:
    index: int
    value: Any


@dataclass(frozen=True)
class Raised:
    index: int
    error: str
    traceback: str


@dataclass(frozen=True)
class BatchResult:
    outcomes: tuple[Done | Raised, ...]
    seconds: float
    """Trial compute time only (no set-up, no transfer): what batch sizing needs."""


@dataclass(frozen=True)
class Lost:
    """A batch that never came back: its worker process died or its node went away."""

    reason: str


@dataclass(frozen=True)
class Failed:
    """A trial given up on after its last attempt."""

    index: int
    error: str
    traceback: str
    attempts: int


class Session(Protocol):
    """An open backend: at most `slots` batches in flight; `wait` returns whichever finishes first."""

    slots: int

    def submit(self, batch: Batch) -> None: ...

    def wait(self) -> tuple[Batch, BatchResult | Lost]: ...


class Backend(Protocol):
    """A frozen dataclass (so `fit_workers` can resize it) that opens sessions for jobs."""

    name: ClassVar[str]
    workers: int

    def open(self, job: Job) -> ContextManager[Session]: ...


def fit_workers(backend: Backend, tasks: int) -> Backend:
    """`backend` with no more workers than there are tasks: 1,000 processes for 60 trials is only start-up."""
    return replace(backend, workers=max(1, min(backend.workers, tasks)))  # type: ignore[type-var]


# --- the driver loop -------------------------------------------------------------------------------
class _BatchSizer:
    """Batches of about BATCH_TARGET_S from the mean measured trial time; single trials until measured."""

    def __init__(self, slots: int):
        self.slots, self.seconds, self.trials = slots, 0.0, 0

    def observe(self, result: BatchResult) -> None:
        self.seconds += result.seconds
        self.trials += len(result.outcomes)

    def size(self, remaining: int) -> int:
        if self.trials == 0:
            return 1
        per_trial = max(self.seconds / self.trials, 1e-6)
        return max(1, min(MAX_BATCH, round(BATCH_TARGET_S / per_trial), remaining // (4 * self.slots)))


def run_tasks(session: Session, tasks: Sequence[TrialTask], retries: int = DEFAULT_RETRIES) -> Iterator[Done | Failed]:
    """Every task's outcome, as batches finish. A trial that raised or was lost goes back in the queue on
    its own (so one bad trial cannot sink a whole batch twice) until it has had 1 + `retries` attempts."""
    fresh = deque(range(len(tasks)))
    again: deque[int] = deque()
    failures = [0] * len(tasks)
    sizer = _BatchSizer(session.slots)
    in_flight = 0
    while fresh or again or in_flight:
        while in_flight < session.slots and (fresh or again):
            picked = [again.popleft()] if again else [fresh.popleft() for _ in range(sizer.size(len(fresh)))]
            session.submit(tuple((i, tasks[i]) for i in picked))
            in_flight += 1
        batch, result = session.wait()
        in_flight -= 1
        if isinstance(result, Lost):
            bad = [(i, result.reason, "") for i, _ in batch]
        else:
            sizer.observe(result)
            bad = [(o.index, o.error, o.traceback) for o in result.outcomes if isinstance(o, Raised)]
            yield from (o for o in result.outcomes if isinstance(o, Done))
        for i, error, trace in bad:
            failures[i] += 1
            if failures[i] > retries:
                yield Failed(i, error, trace, failures[i])
            else:
                again.append(i)


# --- the worker side -------------------------------------------------------------------------------
def task_policy(task: TrialTask, runtime: Runtime) -> Policy:
    """The task's policy, wrapped for a counterfactual replay when the task forces a reuse."""
    policy = make_policy(task.policy, runtime)
    if task.forced is None:
        return policy
    return ForcedReuse(policy, *task.forced)


class _Worker:
    """One worker's runtime and world, built once from the job and reused for every batch."""

    def __init__(self, job: Job, worker_init: Callable[[], None] | None):
        if worker_init is not None:
            worker_init()
        self.job = job
        self.runtime = build_runtime(job.spec, job.bank)
        self.world = make_world(job.spec)

    def run(self, batch: Batch) -> BatchResult:
        start = time.perf_counter()
        outcomes: list[Done | Raised] = []
        for index, task in batch:
            scenario = self.job.scenarios[task.scenario_index]
            try:
                observing = self.job.observe(scenario, task) if self.job.observe else nullcontext(None)
                with observing as observer:
                    result = run_episode(self.world, task_policy(task, self.runtime), scenario, task.seed,
                                         trial=task.trial, profile=self.job.spec.profile, observer=observer)
                outcomes.append(Done(index, self.job.emit(result)))
            except Exception as err:  # one broken trial must not take its batch with it
                outcomes.append(Raised(index, f"{type(err).__name__}: {err}", traceback.format_exc(limit=5)))
        return BatchResult(tuple(outcomes), time.perf_counter() - start)


# --- local ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LocalBackend:
    """`workers` processes on this machine; 1 runs the trials in this process. (Workers are not forked
    from the caller, so a script that asks for more than one needs the `if __name__ == "__main__":` guard.)

    `worker_init` runs once in every worker before its first trial (like ProcessPoolExecutor's
    initializer): the seam to register a plug-in policy or world, and to inject faults in tests."""

    workers: int = 1
    worker_init: Callable[[], None] | None = None
    name: ClassVar[str] = "local"

    @contextmanager
    def open(self, job: Job) -> Iterator[Session]:
        if self.workers <= 1:
            yield _InProcess(_Worker(job, self.worker_init))
            return
        pool = _Pool(job, self.workers, self.worker_init)
        try:
            yield pool
        finally:
            pool.close()


class _InProcess:
    slots = 1

    def __init__(self, worker: _Worker):
        self.worker, self.batch = worker, ()

    def submit(self, batch: Batch) -> None:
        self.batch = batch

    def wait(self) -> tuple[Batch, BatchResult]:
        batch, self.batch = self.batch, ()
        return batch, self.worker.run(batch)


_START_METHOD = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
"""Not fork: the driver may hold threads (a Ray client, gRPC), and a forked child would inherit the
other workers' pipe ends and outlive a killed driver."""


_WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""A worker is one CPU. Multi-threaded BLAS in every worker oversubscribes the cores: measured 3× slower
per trial with 2 workers on 2 cores. (Ray sets OMP_NUM_THREADS for its workers itself.)"""


@contextmanager
def _worker_env() -> Iterator[None]:
    """The environment a worker process starts with (the forkserver, or each spawned child, copies it
    then); variables the user set are kept."""
    added = {k: v for k, v in _WORKER_ENV.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for key in added:
            del os.environ[key]


def _exit_cause(code: int | None) -> str:
    if code is not None and code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


def _mappingproxy(items: dict) -> MappingProxyType:
    return MappingProxyType(items)


def _reduce_mappingproxy(m: MappingProxyType) -> tuple:
    return _mappingproxy, (dict(m),)


# SimConfig's read-only tables are mappingproxies, which plain pickle refuses (Ray's cloudpickle copes).
ForkingPickler.register(MappingProxyType, _reduce_mappingproxy)


class _Pool:
    """Worker processes holding one batch each at a time, so a dead worker's batch is known exactly.

    (multiprocessing.Pool hangs when a worker is killed; ProcessPoolExecutor fails every pending
    future with BrokenProcessPool, charging innocent batches.) A dead worker is replaced."""

    def __init__(self, job: Job, workers: int, worker_init: Callable[[], None] | None):
        self.ctx = mp.get_context(_START_METHOD)
        if _START_METHOD == "forkserver":
            self.ctx.set_forkserver_preload(["memoguard.sim.eval.backends"])  # workers start with the imports done
        self.args = (job, worker_init)
        self.slots = workers
        self.idle = [self._spawn() for _ in range(workers)]
        self.busy: dict[Connection, tuple[BaseProcess, Batch]] = {}

    def _spawn(self) -> tuple[BaseProcess, Connection]:
        ours, theirs = self.ctx.Pipe()
        proc = self.ctx.Process(target=_pool_worker, args=(theirs, *self.args), daemon=True)
        with _worker_env():
            proc.start()
        theirs.close()
        return proc, ours

    def submit(self, batch: Batch) -> None:
        proc, conn = self.idle.pop()
        if not proc.is_alive():  # died while idle: replace it rather than lose a batch to it
            _reap(proc, conn)
            proc, conn = self._spawn()
        try:
            conn.send(batch)
        except OSError:
            pass  # it died just now: wait() reports the batch lost
        self.busy[conn] = (proc, batch)

    def wait(self) -> tuple[Batch, BatchResult | Lost]:
        sentinels = {proc.sentinel: conn for conn, (proc, _) in self.busy.items()}
        first = wait_ready([*self.busy, *sentinels])[0]
        conn = first if isinstance(first, Connection) else sentinels[first]
        proc, batch = self.busy.pop(conn)
        try:
            if conn.poll():
                result = conn.recv()
                self.idle.append((proc, conn))
                return batch, result
        except (EOFError, OSError):
            pass
        _reap(proc, conn)
        self.idle.append(self._spawn())
        return batch, Lost(f"worker process died ({_exit_cause(proc.exitcode)})")

    def close(self) -> None:
        for proc, conn in self.idle:
            try:
                conn.send(None)
            except OSError:
                pass
        for proc, _ in self.busy.values():  # an interrupted sweep: their batches are not wanted
            proc.terminate()
        for proc, conn in [*self.idle, *((p, c) for c, (p, _) in self.busy.items())]:
            _reap(proc, conn)
        self.idle, self.busy = [], {}


def _reap(proc: BaseProcess, conn: Connection) -> None:
    proc.join(5)
    if proc.is_alive():
        proc.kill()
        proc.join()
    conn.close()


def _pool_worker(conn: Connection, job: Job, worker_init: Callable[[], None] | None) -> None:
    """A pool worker: build once, then run batches until told to stop or the driver goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle; it stops the pool
    worker = _Worker(job, worker_init)
    try:
        while (batch := conn.recv()) is not None:
            conn.send(worker.run(batch))
    except (EOFError, OSError):  # the driver died: nobody is left to send results to
        pass


# --- Ray --------------------------------------------------------------------------------------------
_ADDRESS = re.compile(r"(ray://)?(\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):\d{1,5}")


def check_ray_address(address: str | None) -> None:
    if address is not None and address != "auto" and not _ADDRESS.fullmatch(address):
        raise MemoGuardError(f"--ray-address: {address!r} is not auto, ray://HOST:PORT or HOST:PORT")


def probe_address(address: str, timeout_s: float) -> None:
    """Fail within about `timeout_s` (DNS included) unless something accepts TCP connections at the address
    and, for a GCS address (HOST:PORT), answers gRPC's health check as a Ray GCS does (a port that is open
    but is not a GCS would make Ray's connect hang)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    host = host.strip("[]")
    outcome: list[BaseException | None] = []

    def connect() -> None:
        try:
            socket.create_connection((host, int(port)), timeout=timeout_s).close()
            outcome.append(None)
        except OSError as err:
            outcome.append(err)

    probe = threading.Thread(target=connect, daemon=True)  # daemon: a hung DNS lookup cannot hold the exit
    probe.start()
    probe.join(timeout_s)
    if not outcome:
        raise MemoGuardError(f"--ray-address {address}: no answer within {timeout_s:g} s")
    if outcome[0] is not None:
        err = outcome[0]
        cause = "timed out" if isinstance(err, TimeoutError) else (getattr(err, "strerror", None) or str(err))
        raise MemoGuardError(f"--ray-address {address}: cannot reach the Ray cluster ({cause})")
    if not address.startswith("ray://"):
        _check_gcs(address, timeout_s)


def _check_gcs(address: str, timeout_s: float) -> None:
    import grpc  # a dependency of ray[default]
    with grpc.insecure_channel(address) as channel:
        check = channel.unary_unary("/grpc.health.v1.Health/Check", request_serializer=bytes,
                                    response_deserializer=bytes)
        try:
            check(b"", timeout=timeout_s)
        except grpc.RpcError as err:
            raise MemoGuardError(f"--ray-address {address}: not a Ray cluster's GCS (its health check answers "
                                 f"{err.code().name})") from None


def _import_ray():
    try:
        import ray
    except ImportError:
        raise MemoGuardError(f"--backend ray needs Ray, which is not installed: {RAY_INSTALL_HINT}") from None
    return ray


def _ray_reason(err: BaseException) -> str:
    cause = getattr(err, "cause", None) or err  # a RayTaskError wraps what the task raised
    text = str(cause).strip().splitlines()
    return f"{type(cause).__name__}: {text[0] if text else ''}".rstrip(": ")


@dataclass(frozen=True)
class RayBackend:
    """Trial batches as Ray tasks, `workers` in flight at once (one CPU each).

    `address`: None starts a local Ray instance with `workers` CPUs for the run and stops it after;
    `auto` (RAY_ADDRESS, or the cluster `ray start` left on this machine), `ray://HEAD:10001` (Ray
    Client) or `HOST:PORT` (a cluster's GCS) connect to an existing cluster and leave it running. If
    this process is already connected to Ray (a notebook, a test), that connection is used as is.
    `worker_init` as for LocalBackend; it is shipped with the job, so it must be picklable."""

    workers: int = 1
    address: str | None = None
    worker_init: Callable[[], None] | None = None
    name: ClassVar[str] = "ray"

    def __post_init__(self) -> None:
        _import_ray()
        check_ray_address(self.address)

    @contextmanager
    def open(self, job: Job) -> Iterator[Session]:
        ray = _import_ray()
        owned = not ray.is_initialized()
        if owned:
            self._connect(ray)
        try:
            session = _RaySession(ray, job, self)
            try:
                yield session
            finally:
                session.close()
        finally:
            if owned:
                ray.shutdown()

    def _connect(self, ray) -> None:
        target = os.environ.get("RAY_ADDRESS") if self.address == "auto" else self.address
        if target and target != "auto":
            probe_address(target, RAY_PROBE_TIMEOUT_S)
        try:
            if self.address is None:
                ray.init(address="local", num_cpus=self.workers, include_dashboard=False,
                         logging_level=logging.WARNING)
            else:
                ray.init(address=self.address, logging_level=logging.WARNING)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise MemoGuardError(f"--ray-address {self.address}: cannot connect to Ray: {_ray_reason(err)}") from None


class _RaySession:
    def __init__(self, ray, job: Job, backend: RayBackend):
        self.ray, self.slots = ray, backend.workers
        # Retries are run_tasks's, the same on both backends: Ray must not rerun a lost batch itself.
        self.remote = ray.remote(num_cpus=1, max_retries=0)(_ray_batch)
        self.pending: dict[Any, Batch] = {}
        try:
            # The job goes into the object store once; a ref inside a list reaches each task unresolved,
            # and every worker process fetches it on its first batch only.
            self.box = [ray.put((job, backend.worker_init))]
            ray.get(self.remote.remote(self.box, ()))  # fail fast if workers cannot import or build the job
        except (ray.exceptions.RayError, ImportError) as err:  # (a Ray Client server unpickles a put itself)
            raise MemoGuardError(f"the Ray cluster cannot run the trials ({_ray_reason(err)}); install the "
                                 f"same memoguard on every node: {RAY_INSTALL_HINT}") from None

    def submit(self, batch: Batch) -> None:
        self.pending[self.remote.remote(self.box, batch)] = batch

    def wait(self) -> tuple[Batch, BatchResult | Lost]:
        (ref,), _ = self.ray.wait(list(self.pending), num_returns=1)
        batch = self.pending.pop(ref)
        try:
            return batch, self.ray.get(ref)
        except self.ray.exceptions.RayError as err:
            return batch, Lost(_ray_reason(err))

    def close(self) -> None:
        for ref in self.pending:  # an interrupted sweep: do not leave its batches running on a cluster
            self.ray.cancel(ref)
        self.pending = {}


_RAY_WORKER: dict[str, _Worker] = {}


def _ray_batch(box: list, batch: Batch) -> BatchResult:
    """A Ray task. The worker is built on a process's first batch of a job and reused after."""
    import ray
    key = box[0].hex()
    if key not in _RAY_WORKER:
        _RAY_WORKER.clear()  # one job per worker process: drop the previous sweep's bank
        job, worker_init = ray.get(box[0])
        _RAY_WORKER[key] = _Worker(job, worker_init)
    return _RAY_WORKER[key].run(batch)


def make_backend(kind: str, workers: int, ray_address: str | None = None) -> Backend:
    """The backend the command line asks for (`--backend`, `--workers`, `--ray-address`)."""
    if kind == "local":
        if ray_address is not None:
            raise MemoGuardError("--ray-address needs --backend ray")
        return LocalBackend(workers)
    if kind == "ray":
        return RayBackend(workers, ray_address)
    raise MemoGuardError(f"--backend: unknown backend {kind!r}; choose local or ray")
