"""Where independent tasks run: in this process, in a local process pool, or as Ray tasks.

`mifkit run`, `mifkit ablate` and `mifkit tune` hand their work to an executor as a list of
independent tasks (one sequence each) and get the results back *in task order*, so what is
written afterwards does not depend on which executor ran the tasks or in which order they
finished: results are byte-identical across executors.

* `local` (`LocalExecutor`): `jobs == 1` runs the tasks in this process; `jobs > 1` uses a
  `concurrent.futures.ProcessPoolExecutor`.
* `ray` (`RayExecutor`): one Ray task per item. `ray.init()` starts a local Ray instance by
  default; `--ray-address HOST:PORT` (or `auto`, or `ray://HOST:PORT` for Ray Client) joins an
  existing cluster, whose nodes need mifkit installed and the data at the same paths. A Ray
  instance this process already started (a test, a notebook) is reused as it is.

Scheduling is left to the engines: there is no home-made scheduler here.
"""

from __future__ import annotations

import signal
import socket
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Iterable, Iterator

from mifkit.errors import MifkitError

EXECUTORS = ("local", "ray")
TUNE_EXTRA = "pip install 'mifkit[tune]'"
# How long a --ray-address gets to accept a TCP connection before it counts as not answering.
CONNECT_TIMEOUT_S = 5.0


class LocalExecutor:
    """In this process (`jobs == 1`) or in a pool of `jobs` worker processes."""

    name = "local"
    remote = False

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = max(1, int(jobs))

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """`fn(item)` for every item, results in item order."""
        items = list(items)
        if self.jobs == 1 or len(items) <= 1:
            for item in items:
                yield fn(item)
            return
        # SIGINT is blocked while the pool forks its workers (all of them, at the first submit): a
        # Ctrl-C that lands inside a fork is otherwise raised in an at-fork callback and dropped by
        # CPython. Held back, it is delivered on unblocking; the workers unblock it themselves.
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            pool = ProcessPoolExecutor(max_workers=min(self.jobs, len(items)), initializer=_unblock_sigint)
            futures = [pool.submit(fn, item) for item in items]
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        with pool:
            try:
                for future in futures:
                    yield future.result()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise


def _unblock_sigint() -> None:
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


class RayExecutor:
    """One Ray task per item; `ray.get` in item order, so results are ordered like the items."""

    name = "ray"
    remote = True

    def __init__(self, address: str | None = None, *, num_cpus: int | None = None) -> None:
        ray = import_ray()
        if address is not None:
            check_ray_address(address)
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "logging_level": "ERROR"}
            if address is not None:
                kwargs["address"] = address
            elif num_cpus is not None:
                kwargs["num_cpus"] = num_cpus
            try:
                ray.init(**kwargs)
            except Exception as err:  # noqa: BLE001 - Ray raises many types; each is a user-facing failure
                where = f"the Ray cluster at {address!r}" if address else "a local Ray instance"
                first = (str(err).strip().splitlines() or [type(err).__name__])[0]
                raise MifkitError(f"could not start or join {where}: {type(err).__name__}: {first}",
                                  key="--ray-address" if address else "--executor") from None
        self._ray = ray
        self._tasks: dict[Callable, Any] = {}

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        task = self._tasks.get(fn)
        if task is None:
            task = self._tasks[fn] = self._ray.remote(fn)
        refs = [task.remote(item) for item in items]
        for ref in refs:
            try:
                yield self._ray.get(ref)
            except self._ray.exceptions.RayTaskError as err:
                cause = getattr(err, "cause", None)
                if isinstance(cause, MifkitError):  # a user error inside a task: the same one line
                    raise MifkitError(cause.message, file=cause.file, line=cause.line, key=cause.key) from None
                raise


def import_ray():
    try:
        import ray
    except ImportError:
        raise MifkitError(f"--executor ray needs Ray, an optional extra: {TUNE_EXTRA}",
                          key="--executor") from None
    return ray


def check_ray_address(address: str) -> None:
    """A `host:port` (or `ray://host:port`) that accepts no TCP connection is refused at once,
    instead of Ray's minute of retries; `auto` and `local` are left to Ray."""
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port_text = hostport.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise MifkitError(f"expected HOST:PORT, ray://HOST:PORT or auto, got {address!r}", key="--ray-address")
    try:
        with socket.create_connection((host.strip("[]"), int(port_text)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as err:
        raise MifkitError(f"no Ray cluster answers at {address!r}: {err.strerror or type(err).__name__}",
                          key="--ray-address") from None


def make_executor(name: str = "local", *, jobs: int = 1, ray_address: str | None = None):
    """The executor a command's `--executor`, `--jobs` and `--ray-address` name."""
    if name not in EXECUTORS:
        raise MifkitError(f"unknown executor {name!r}; expected one of {', '.join(EXECUTORS)}", key="--executor")
    if name == "local":
        if ray_address is not None:
            raise MifkitError("--ray-address needs --executor ray", key="--ray-address")
        return LocalExecutor(jobs)
    return RayExecutor(ray_address)


def add_executor_options(parser, *, jobs: bool = False) -> None:
    """`--executor local|ray` and `--ray-address` (and `--jobs`) on a subcommand's parser."""
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help="where sequences are tracked: local (this process, or --jobs processes) or ray "
                             "(Ray tasks; a local Ray instance unless --ray-address)")
    parser.add_argument("--ray-address", metavar="ADDR",
                        help="an existing Ray cluster (HOST:PORT, ray://HOST:PORT or auto) for --executor ray")
    if jobs:
        from mifkit.cli import positive_int

        parser.add_argument("--jobs", type=positive_int, default=1, help="local worker processes")
