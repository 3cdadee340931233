"""Processes of the Zenoh service for the tests: ``pcv`` subcommands with their
output in files, stopped with SIGINT (tests/service/test_node.py, tests/service/test_drive.py)."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

from tests.helpers import PAPER as PAPER_PATH
from tests.helpers import ROOT

PAPER = str(PAPER_PATH)


class PcvProcess:
    """``python -m allocator.cli ARGS...``; :meth:`stop` sends SIGINT and keeps its log.

    stdout and stderr go to files, not pipes: a pipe nobody reads fills up (64 KiB)
    and blocks the node in its next log write, which looked like a shutdown hang.
    """

    COMMAND: tuple[str, ...] = ("-m", "allocator.cli")  #: what the Python runs, before ARGS

    def __init__(self, *args: str):
        self._log_file = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 (closed by stop)
        self._out_file = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115
        self.process = subprocess.Popen(
            [sys.executable, *self.COMMAND, *args],
            cwd=ROOT,
            stderr=self._log_file,
            stdout=self._out_file,
            text=True,
        )
        self.log = ""  # stderr (the log), read at stop
        self.out = ""  # stdout, read at stop

    def read_log(self) -> str:
        self._log_file.seek(0)
        return self._log_file.read()

    def _read_out(self) -> str:
        self._out_file.seek(0)
        return self._out_file.read()

    def wait_for_log(self, text: str, timeout: float = 60.0) -> None:
        """Until ``text`` is in the log; fails if the process exits or after ``timeout``
        (a bound against hangs, not a timing requirement)."""
        self._wait_for(self.read_log, text, "logged", timeout)

    def wait_for_output(self, text: str, timeout: float = 60.0) -> None:
        """Until ``text`` is in stdout (written unbuffered: :class:`PythonProcess`);
        fails as :meth:`wait_for_log` does."""
        self._wait_for(self._read_out, text, "printed", timeout)

    def _wait_for(self, read: Callable[[], str], text: str, what: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while text not in read():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(
                    f"{text!r} not {what} (exit code {self.process.poll()}); "
                    f"stdout:\n{self._read_out()[-2000:]}\nlog:\n{self.read_log()[-4000:]}"
                )
            time.sleep(0.05)

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself; kill it after ``timeout``."""
        try:
            self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            raise AssertionError(
                f"did not exit within {timeout:g} s; log:\n{self.read_log()[-4000:]}"
            ) from None
        finally:
            self.log, self.out = self.read_log(), self._read_out()
        return self.process.returncode

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            self.log, self.out = self.read_log(), self._read_out()
            raise AssertionError(
                f"did not stop within 15 s of SIGINT; log:\n{self.log[-4000:]}"
            ) from None
        self.log, self.out = self.read_log(), self._read_out()
        return self.process.returncode


class PythonProcess(PcvProcess):
    """``python -u ARGS...`` (a script, or ``-c CODE``) with its output in files as a
    ``pcv`` process has it; unbuffered, so :meth:`wait_for_output` sees each line as it
    is printed."""

    COMMAND = ("-u",)


class Node(PcvProcess):
    """A ``pcv serve`` process of the paper experiment."""

    def __init__(self, vehicle: str, *endpoints: str, mode: str = "pinv"):
        self.vehicle = vehicle
        super().__init__("-v", "serve", PAPER, "--vehicle", vehicle, "--mode", mode, *endpoints)


@contextlib.contextmanager
def stopped_at_exit(*processes: PcvProcess):
    """Yield; then stop every process (SIGINT, killed if it hangs) whatever happened."""
    try:
        yield processes
    finally:
        for process in processes:
            with contextlib.suppress(AssertionError):
                process.stop()


@contextlib.contextmanager
def nodes(*specs):
    """Start ``Node(*spec)`` for each spec; stop them all on exit."""
    started = []
    try:
        for spec in specs:
            started.append(Node(*spec))
        yield started
    finally:
        for node in started:
            with contextlib.suppress(AssertionError):
                node.stop()
