"""One executor switch for embarrassingly parallel work: a local process pool, or a Ray cluster.

Work is a list of task specs (small picklable dicts) that carry their own `seed` and `index`; a task
function draws all its randomness from its spec, so the results are identical, bit for bit, whichever
executor and however many workers ran them. Results come back in task order.

- `local` (the default): a pool of `workers` spawned processes (one worker runs in this process).
- `ray`: a private Ray cluster on this machine (127.0.0.1 only) with `workers` CPUs, started on the fly.
- `ray://HOST:PORT`: an existing Ray cluster, through Ray Client (dronelight must be installed there).

Every worker runs torch with one thread. A task that raises, or whose worker dies, is retried once; if
it fails again it becomes a `TaskFailure` naming its index and seed. One tqdm bar counts finished tasks.
"""
from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from .errors import InputError

SPEC_HELP = ("where the tasks run: local (a process pool, the default), ray (a local Ray cluster "
             "started on the fly), or ray://HOST:PORT (an existing Ray cluster)")
RAY_OBJECT_STORE = 200 * 1024**2  # a local cluster's object store: results are small dicts and images


@dataclass(frozen=True)
class TaskFailure:
    """A task that failed on every attempt: its position in the task list, its seed and the last error."""

    index: int
    seed: object
    error: str
    attempts: int

    def to_json(self) -> dict:
        """A JSON-able record for result files."""
        return {"index": self.index, "seed": self.seed, "error": self.error, "attempts": self.attempts}


class TaskFailed(RuntimeError):
    """A task failed twice (failures="raise"); `.failures` names them, `.results` holds what had finished
    and was not yet handed out (None elsewhere)."""

    def __init__(self, failures: list[TaskFailure], results: list):
        self.failures, self.results = failures, results
        first = failures[0]
        super().__init__(f"{len(failures)} of {len(results)} tasks failed; first: task {first.index} "
                         f"(seed {first.seed}): {first.error}")


def parse_spec(spec: str) -> tuple[str, str | None]:
    """`local` -> ("local", None); `ray` -> ("ray", None); `ray://HOST:PORT` -> ("ray", "ray://HOST:PORT")."""
    text = (spec or "local").strip()
    if text in ("local", "ray"):
        return text, None
    if text.startswith("ray://"):
        host, _, port = text[len("ray://"):].rpartition(":")
        if host and port.isdigit() and 0 < int(port) < 65536:
            return "ray", text
    raise InputError(f"--executor {spec!r}: expected local, ray or ray://HOST:PORT")


def add_arguments(parser, workers: bool = True) -> None:
    """Add `--executor` (and `--workers`) to an argparse subcommand."""
    parser.add_argument("--executor", default="local", help=SPEC_HELP)
    if workers:
        parser.add_argument("--workers", type=int, default=1,
                            help="worker processes (local) or CPUs of the local Ray cluster")


def from_args(args, progress: bool = True) -> "Executor":
    """The executor an argparse namespace asks for (`--executor`, `--workers`)."""
    return Executor(getattr(args, "executor", "local"), workers=getattr(args, "workers", 1), progress=progress)


def _one_thread() -> None:
    """Run torch (and OpenMP) with one thread in a worker, so workers do not fight over cores.

    torch reads OMP_NUM_THREADS when a task first imports it; one imported already is set directly.
    """
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _attempt(fn: Callable, spec) -> tuple[bool, object]:
    """Run one task in a worker: (True, result), or (False, the error's last line) if it raised."""
    try:
        return True, fn(spec)
    except Exception as e:  # noqa: BLE001 - any task error is reported, with its seed, by the parent
        tb = traceback.extract_tb(e.__traceback__)
        where = f" at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno}" if tb else ""
        return False, f"{type(e).__name__}: {e}{where}"


def _ray_attempt(fn: Callable, spec) -> tuple[bool, object]:
    """`_attempt` inside a Ray worker (one torch thread there too)."""
    _one_thread()
    return _attempt(fn, spec)


class _Inline:
    """One worker: run tasks here, one at a time, with one torch thread (restored afterwards)."""

    workers = 1

    def __init__(self):
        self.queue: list = []

    def submit(self, key, fn, spec) -> None:
        self.queue.append((key, fn, spec))

    def wait(self) -> list:
        key, fn, spec = self.queue.pop(0)
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return [(key, *_attempt(fn, spec))]
        finally:
            torch.set_num_threads(threads)

    def cancel(self) -> None:
        self.queue.clear()

    def close(self) -> None:
        self.cancel()


class _Pool:
    """`workers` spawned processes; a pool whose worker died is replaced, and its tasks fail one attempt."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool = None
        self.pending: dict = {}

    def _new_pool(self):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                   initializer=_one_thread)

    def submit(self, key, fn, spec) -> None:
        from concurrent.futures.process import BrokenProcessPool

        if self.pool is None:
            self.pool = self._new_pool()
        try:
            fut = self.pool.submit(_attempt, fn, spec)
        except BrokenProcessPool:  # a worker died before we heard of it: replace the pool now
            self.pool.shutdown(wait=False, cancel_futures=True)
            self.pool = self._new_pool()
            fut = self.pool.submit(_attempt, fn, spec)
        self.pending[fut] = (key, self.pool)

    def wait(self) -> list:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        done, _ = wait(list(self.pending), return_when=FIRST_COMPLETED)
        out = []
        for fut in done:
            key, pool = self.pending.pop(fut)
            try:
                out.append((key, *fut.result()))
            except BrokenProcessPool as e:
                if pool is self.pool:  # replace it once; its other tasks come back broken too
                    pool.shutdown(wait=False, cancel_futures=True)
                    self.pool = self._new_pool()
                out.append((key, False, f"worker died: {e}"))
            except Exception as e:  # noqa: BLE001 - e.g. a result that cannot be unpickled
                out.append((key, False, f"{type(e).__name__}: {e}"))
        return out

    def cancel(self) -> None:
        for fut in self.pending:
            fut.cancel()
        self.pending.clear()

    def close(self) -> None:
        self.cancel()
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


class _Ray:
    """Tasks on a Ray cluster: a private local one with `workers` CPUs, or an existing one at `address`."""

    def __init__(self, workers: int, address: str | None, runtime_env: dict | None = None):
        if address is None:
            # a private cluster binds to 127.0.0.1 only (Ray's default on Linux is the public interface);
            # Ray reads this when imported, so one imported already is told directly
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
            constants = sys.modules.get("ray._private.ray_constants")
            if constants is not None and hasattr(constants, "ENABLE_RAY_CLUSTER"):
                constants.ENABLE_RAY_CLUSTER = os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] not in ("0", "false")
        try:
            import ray
        except ImportError:
            raise InputError("--executor ray needs Ray: pip install 'dronelight[ray]'") from None
        self.ray = ray
        self.owned = False
        if not ray.is_initialized():
            if address is None:
                from ray.job_config import JobConfig

                # workers import what this process imports (as spawned pool workers do)
                paths = [p for p in sys.path if p and os.path.isdir(p)]
                ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False,
                         object_store_memory=RAY_OBJECT_STORE, runtime_env=runtime_env,
                         job_config=JobConfig(code_search_path=paths))
            else:
                try:
                    ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
                except Exception as e:  # noqa: BLE001 - connection errors come in many types
                    raise InputError(f"--executor {address}: cannot connect to the Ray cluster ({e})") from None
            self.owned = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", workers)))
        self.remote = ray.remote(num_cpus=1, max_retries=0)(_ray_attempt)
        self.pending: dict = {}

    def submit(self, key, fn, spec) -> None:
        self.pending[self.remote.remote(fn, spec)] = key

    def wait(self) -> list:
        ray = self.ray
        refs = list(self.pending)
        ready, _ = ray.wait(refs, num_returns=1)
        more, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
        out = []
        for ref in dict.fromkeys(ready + more):
            key = self.pending.pop(ref)
            try:
                out.append((key, *ray.get(ref)))
            except Exception as e:  # noqa: BLE001 - worker crashed, node lost, result lost
                out.append((key, False, f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"))
        return out

    def cancel(self) -> None:
        for ref in self.pending:
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - finished meanwhile, or a client that cannot force
                pass
        self.pending.clear()

    def close(self) -> None:
        self.cancel()
        if self.owned and self.ray.is_initialized():
            self.ray.shutdown()
        self.owned = False


class Executor:
    """Runs seeded tasks on `local` processes or on Ray; the same results in the same order on either.

    `tasks_run` and `tasks_failed` count every task that finished (or failed for good) so far.
    """

    def __init__(self, spec: str = "local", workers: int = 1, retries: int = 1, progress: bool = True,
                 runtime_env: dict | None = None):
        self.kind, self.address = parse_spec(spec)
        if int(workers) < 1:
            raise InputError("--workers must be >= 1")
        if retries < 0:
            raise InputError("retries must be >= 0")
        self.spec = spec or "local"
        self.requested_workers = int(workers)
        self.retries, self.progress, self.runtime_env = retries, progress, runtime_env
        self.tasks_run = self.tasks_failed = self.tasks_retried = 0
        self._backend = None

    @property
    def backend(self):
        """The pool or cluster connection, made on first use."""
        if self._backend is None:
            n = self.requested_workers
            if self.kind == "ray":
                self._backend = _Ray(n, self.address, self.runtime_env)
            else:
                self._backend = _Inline() if n == 1 else _Pool(n)
        return self._backend

    @property
    def workers(self) -> int:
        """Workers that run tasks at once (a Ray cluster's CPUs)."""
        return self.backend.workers

    def imap(self, fn: Callable, specs: Iterable, desc: str = "tasks", ahead: int | None = None,
             failures: str = "record") -> Iterator:
        """Results of `fn(spec)` in task order, each as soon as it and those before it are ready.

        At most `ahead` tasks run beyond the one the caller waits for (default: twice the workers). A
        failed task yields a `TaskFailure` (failures="record") or raises `TaskFailed` (failures="raise").
        """
        if failures not in ("record", "raise"):
            raise ValueError("failures must be 'record' or 'raise'")
        from tqdm import tqdm

        specs = list(specs)
        n, backend = len(specs), self.backend
        ahead = max(1, ahead or 2 * backend.workers)
        attempts, done = [0] * n, {}
        next_submit = next_yield = 0
        bar = tqdm(total=n, desc=desc, disable=not self.progress or n < 2, mininterval=2, file=sys.stderr)
        try:
            while next_yield < n:
                while next_submit < n and next_submit < next_yield + ahead:
                    backend.submit(next_submit, fn, specs[next_submit])
                    next_submit += 1
                for i, ok, value in backend.wait():
                    attempts[i] += 1
                    if not ok and attempts[i] <= self.retries:
                        self.tasks_retried += 1
                        bar.write(f"{desc}: task {i} (seed {_seed(specs[i])}) failed, retrying: {value}",
                                  file=sys.stderr)
                        backend.submit(i, fn, specs[i])
                        continue
                    self.tasks_run += 1
                    if not ok:
                        self.tasks_failed += 1
                        value = TaskFailure(i, _seed(specs[i]), str(value), attempts[i])
                        bar.write(f"{desc}: task {i} (seed {value.seed}) failed: {value.error}", file=sys.stderr)
                        if failures == "raise":
                            raise TaskFailed([value], [done.get(j) for j in range(n)])
                    done[i] = value
                    bar.update(1)
                while next_yield in done:
                    yield done.pop(next_yield)
                    next_yield += 1
        finally:
            bar.close()
            backend.cancel()

    def map(self, fn: Callable, specs: Iterable, desc: str = "tasks", failures: str = "record") -> list:
        """`[fn(s) for s in specs]`, run in parallel, all tasks submitted at once.

        A task that failed twice is a `TaskFailure` in the list (failures="record"), or all tasks finish
        and then `TaskFailed` is raised (failures="raise").
        """
        specs = list(specs)
        out = list(self.imap(fn, specs, desc, ahead=max(1, len(specs))))
        bad = [r for r in out if isinstance(r, TaskFailure)]
        if bad and failures == "raise":
            raise TaskFailed(bad, out)
        return out

    def close(self) -> None:
        """Stop the workers (and a Ray cluster this executor started)."""
        if self._backend is not None:
            self._backend.close()
            self._backend = None

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Executor({self.spec!r}, workers={self.requested_workers})"


def _seed(spec):
    return spec.get("seed") if isinstance(spec, dict) else None


def chunks(total: int, size: int, seed: int, **extra) -> list[dict]:
    """Task specs that split `total` items into chunks of `size`: {seed, index, start, n, **extra}.

    A chunk task seeds itself from (seed, index) and makes items start .. start + n - 1.
    """
    if total < 0 or size < 1:
        raise InputError("chunks need total >= 0 and size >= 1")
    return [{"seed": seed, "index": k, "start": a, "n": min(size, total - a), **extra}
            for k, a in enumerate(range(0, total, size))]


def stream(fn: Callable, specs: Iterable, executor: str | Executor = "local", workers: int = 1,
           desc: str = "tasks", ahead: int | None = None) -> Iterator:
    """`fn(spec)` results in task order while later tasks still run, e.g. training samples from Ray.

    Raises `TaskFailed` if a task fails twice. An executor named by its spec (local, ray, ray://HOST:PORT)
    is started here and closed when the stream ends; an `Executor` given is left open.
    """
    own = not isinstance(executor, Executor)
    ex = Executor(executor, workers=workers) if own else executor
    try:
        yield from ex.imap(fn, specs, desc, ahead=ahead, failures="raise")
    finally:
        if own:
            ex.close()
