"""The campaign on Ray: the task that runs one run on a worker, and the engine that
starts (or joins) Ray, keeps every CPU busy and hands back each row as its run ends.

This is the only module that imports ``ray`` (an import-linter contract): the
allocator, the node and ``pcv compare`` never load it.

Local by default: :class:`RayEngine` starts an embedded Ray bound to 127.0.0.1 only
(every Ray process listens on loopback; no dashboard), with ``cpus`` CPUs, and stops
it at the end. With an address (``--address`` or ``RAY_ADDRESS``) it joins that
cluster instead and leaves it running. Tasks are shipped by value (the validated
:class:`~pcv_sim.experiment.Experiment` of each run), so a worker needs the package
installed but no checkout and no config file.
"""

from __future__ import annotations

import logging
import os
import socket
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from types import TracebackType
from typing import Any

from allocator.errors import EngineError, RunTimeoutError
from allocator.extras import needs_extra
from pcv_sim.campaign.progress import CampaignProgress
from pcv_sim.campaign.spec import RunSpec
from pcv_sim.campaign.table import RunTable, result_row
from pcv_sim.experiment import run_mode

log = logging.getLogger("pcv.campaign")

#: set to "0" before ``import ray``, Ray takes this machine for a single-node one and
#: binds every server (GCS, raylet, object manager, workers) to 127.0.0.1 only
LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
LOOPBACK = "127.0.0.1"
#: the local Ray's workers' niceness (Ray's default is 15)
WORKER_NICENESS = 0
#: seconds between two reads of the cluster's CPUs (it may grow or shrink)
CAPACITY_REFRESH = 5.0
#: a task still running this long after its own timeout is killed from the driver [s]
HARD_TIMEOUT_GRACE = 30.0

#: the function a worker runs: ``task(campaign, spec, timeout)`` -> the run's row
Task = Callable[[str, RunSpec, float], dict[str, Any]]


def worker_name() -> str:
    """``host:pid`` of this process (a row's ``worker``)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def one_line(exc: BaseException) -> str:
    """``Type: first line of the message``."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def run_spec(campaign: str, spec: RunSpec, timeout: float) -> dict[str, Any]:
    """The task: run ``spec`` in this process; its row, with its metrics or its error.

    A failed run never raises: an exception (e.g. a diverged simulation) is an
    ``error`` row, a run past ``timeout`` seconds of wall time a ``timeout`` row (the
    run checks its budget about 100 times, :func:`pcv_sim.experiment.run_mode`'s progress).
    """
    worker = worker_name()
    deadline = time.perf_counter() + timeout

    def check_budget(fraction: float) -> None:
        if time.perf_counter() > deadline:
            raise RunTimeoutError(f"timeout: the run took more than {timeout:g} s")

    try:
        record = run_mode(spec.experiment, spec.mode, progress=check_budget)
    except RunTimeoutError as exc:
        return result_row(campaign, spec, status="timeout", error=str(exc), worker=worker)
    except Exception as exc:
        return result_row(
            campaign,
            spec,
            status="error",
            error=one_line(exc),
            error_detail="".join(traceback.format_exception(exc)),
            worker=worker,
        )
    return result_row(campaign, spec, metrics=record.metrics(), worker=worker)


class RayEngine:
    """Ray for one campaign (a context manager).

    Args:
        address: a running cluster's address (``HEAD:6379``, ``ray://...``); default
            ``RAY_ADDRESS``, and without it (or ``local``) an embedded local Ray on
            loopback.
        cpus: the local Ray's CPUs (default: the machine's); ignored with an address.
        verbose: let Ray log its INFO lines.

    Make it before anything imports ray (``require_extra("campaign", ...)`` does): a
    local engine sets :data:`LOOPBACK_ENV`, which ray reads at import. If Ray is
    already initialized in this process (a test's fixture), it is used as it is and
    left running.
    """

    def __init__(self, address: str | None = None, cpus: int | None = None, verbose: bool = False):
        address = address or os.environ.get("RAY_ADDRESS") or None
        self.address = None if address == "local" else address
        self.cpus = cpus
        self.verbose = verbose
        self._owned = False
        if self.local:
            os.environ[LOOPBACK_ENV] = "0"  # read by ray at import: before anything imports it

    def __enter__(self) -> RayEngine:
        self.start()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.stop()

    @property
    def local(self) -> bool:
        """An embedded Ray of this process (no address)."""
        return self.address is None

    def start(self) -> None:
        """Start the local Ray, or join the cluster.

        Raises:
            MissingExtraError: ray is not installed (the ``[campaign]`` extra).
            EngineError: the cluster cannot be joined; the local Ray would not be on
                loopback only.
        """
        with needs_extra("campaign", "pcv campaign"):
            import ray
        if ray.is_initialized():
            return
        level = logging.INFO if self.verbose else logging.ERROR
        try:
            if self.local:
                ray.init(
                    address="local",
                    num_cpus=self.cpus or os.cpu_count() or 1,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level=level,
                    # Ray nices its workers to 15 by default: a run would then get less
                    # of a shared machine than the same run under `pcv run`
                    _system_config={"worker_niceness": WORKER_NICENESS},
                )
            else:
                ray.init(address=self.address, log_to_driver=False, logging_level=level)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = "a local Ray" if self.local else f"the Ray cluster at {self.address}"
            raise EngineError(f"cannot start {where}: {one_line(exc)}") from None
        self._owned = True
        if self.local and ray.util.get_node_ip_address() != LOOPBACK:
            self.stop()
            raise EngineError(
                f"the local Ray would listen on {ray.util.get_node_ip_address()}, not "
                f"{LOOPBACK} only (was ray imported before {LOOPBACK_ENV} was set?)"
            )
        log.info("ray %s: %s", ray.__version__, ray.cluster_resources())

    def stop(self) -> None:
        """Stop the local Ray or leave the cluster (not a Ray this engine did not start)."""
        if self._owned:
            import ray

            ray.shutdown()
            self._owned = False

    def capacity(self) -> int:
        """The cluster's CPUs now (tasks take one each)."""
        import ray

        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def rows(
        self,
        campaign: str,
        specs: Sequence[RunSpec],
        timeout: float,
        task: Task = run_spec,
    ) -> Iterator[dict[str, Any]]:
        """The row of each run of ``specs``, in the order they end.

        At most the cluster's CPUs plus one tasks are in flight, so a free CPU takes
        the next run at once and a run's time in flight is about its run time. A task
        that raises, whose worker dies, or that outlives its own timeout by
        :data:`HARD_TIMEOUT_GRACE` (killed) yields an error or timeout row. Leaving
        the iteration early (an error, Ctrl-C) cancels the tasks in flight on a
        cluster; a local Ray's are ended by its shutdown.

        Args:
            task: what a worker runs (default :func:`run_spec`); shipped by value or
                by reference like any Ray task (workers share the driver's sys.path).
        """
        import ray

        remote = ray.remote(num_cpus=1, max_retries=0)(task)
        queue = list(specs)
        pending: dict[Any, tuple[RunSpec, float]] = {}  # ObjectRef -> (spec, submitted)
        hard_timeout = timeout + max(HARD_TIMEOUT_GRACE, 0.5 * timeout)
        capacity, read_at = self.capacity(), time.perf_counter()
        try:
            while queue or pending:
                if time.perf_counter() - read_at > CAPACITY_REFRESH:
                    capacity, read_at = self.capacity(), time.perf_counter()
                while queue and len(pending) < capacity + 1:
                    spec = queue.pop(0)
                    pending[remote.remote(campaign, spec, timeout)] = (spec, time.perf_counter())
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                if ready:  # and whatever else has ended meanwhile
                    ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=0)
                for ref in ready:
                    spec, _ = pending.pop(ref)
                    yield self._row_of(ref, campaign, spec)
                now = time.perf_counter()
                for ref, (spec, submitted) in list(pending.items()):
                    if now - submitted > hard_timeout:
                        ray.cancel(ref, force=True)
                        del pending[ref]
                        yield result_row(
                            campaign,
                            spec,
                            status="timeout",
                            error=f"timeout: killed after {now - submitted:.0f} s in flight",
                        )
                if not ready:
                    yield {}  # a heartbeat: the caller may redraw its progress
        finally:
            # Leaving early (Ctrl-C, an error): a local Ray's shutdown ends its workers; on
            # a cluster the tasks are cancelled (not forced: force-cancelling a task whose
            # reply is on its way can abort the driver inside Ray, 2.60's task_manager.cc)
            if pending and not self.local:
                for ref in pending:
                    ray.cancel(ref, force=False)

    @staticmethod
    def _row_of(ref: Any, campaign: str, spec: RunSpec) -> dict[str, Any]:
        """The task's row, or an error row when it raised or its worker died."""
        import ray

        try:
            row: dict[str, Any] = ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            cause = exc.cause if isinstance(exc.cause, BaseException) else exc
            return result_row(
                campaign, spec, status="error", error=one_line(cause), error_detail=str(exc)
            )
        except ray.exceptions.RayError as exc:  # the worker died, the task was cancelled
            return result_row(
                campaign, spec, status="error", error=one_line(exc), error_detail=str(exc)
            )
        return row

    def run(
        self,
        campaign: str,
        specs: Sequence[RunSpec],
        table: RunTable,
        timeout: float,
        progress: CampaignProgress | None = None,
        task: Task = run_spec,
    ) -> dict[str, int]:
        """Run ``specs``, writing each row to ``table`` as it ends.

        Returns:
            rows written per status (``ok``, ``error``, ``timeout``).
        """
        counts = {"ok": 0, "error": 0, "timeout": 0}
        for row in self.rows(campaign, specs, timeout, task):
            if not row:
                if progress is not None:
                    progress.tick()
                continue
            table.write(row)
            counts[row["status"]] += 1
            if row["status"] != "ok":
                log.warning(
                    "%s %s seed %d: %s", spec_label(row), row["mode"], row["seed"], row["error"]
                )
            if progress is not None:
                progress.run_ended(row["status"] == "ok")
        return counts


def spec_label(row: dict[str, Any]) -> str:
    """``scenario`` or ``scenario {"a.b": 1}`` of a row."""
    parameters = row.get("parameters") or "{}"
    return row["scenario"] + ("" if parameters == "{}" else f" {parameters}")
