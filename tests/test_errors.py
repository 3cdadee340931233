"""The exception tree (allocator/errors.py, issue 10 item 6): every class pickles and
crosses a spawned process intact, ends ``pcv`` with its documented exit code, and a
``pcv compare`` worker that raises it (or dies) never hangs the parent.

Regression: ``InputError(argument, message)`` and ``ConfigError(path, key, message,
value)`` pickled as their formatted message only, so unpickling them in the parent
failed, the process pool's result thread died, and ``pcv compare`` waited forever.
"""

from __future__ import annotations

import ast
import multiprocessing
import os
import pickle
import re
import signal
import subprocess
import sys
import threading
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from allocator import errors
from tests.helpers import PAPER as PAPER_PATH
from tests.helpers import ROOT

PAPER = str(PAPER_PATH)
WAIT = 180.0  # [s] generous bound on a subprocess that must end by itself

#: constructor arguments of one instance of each class, as its raisers pass them
ARGUMENTS = {
    errors.PcvError: ("something failed",),
    errors.InputError: ("duration", "must be > 0"),
    errors.ConfigError: ("configs/x.toml", "trajectory.segments[0].speed", "must be > 0", -0.2),
    errors.UnknownModeError: ("unknown mode 'lqr'",),
    errors.UnknownSolverError: ("unknown QP backend 'nope'",),
    errors.MessageError: ("encoder_frame: not a valid message",),
    errors.RecordingError: ("x.mcap: no pcv messages",),
    errors.PlantError: ("simulation diverged at t = 1.0000 s",),
    errors.ServiceRunError: ("mode qp over zenoh: a node process exited without a result",),
    errors.WorkerError: ("mode qp: the worker process ended without a result",),
    errors.NodeNotAnswering: ("no allocator node answers on pcv/x/health within 1 s",),
    errors.DriveError: ("no allocator on pcv/x/alive/allocator within 30 s",),
    errors.ReplayClientError: ("3 frames in a row unanswered",),
    errors.SessionOpenError: (
        "cannot connect to tcp/127.0.0.1:9: nothing listens there",
        ("tcp/127.0.0.1:9",),
    ),
    errors.MissingExtraError: ("pcv compare", "sim"),
    errors.RunTimeoutError: ("the run took more than 600 s",),
    errors.EngineError: ("cannot start the Ray cluster at 10.0.0.1:6379: no such cluster",),
}
#: the documented exit codes (docs/api.md, "Errors and exit codes")
EXIT_CODES = {
    errors.PcvError: 1,
    errors.InputError: 2,
    errors.ConfigError: 2,
    errors.UnknownModeError: 2,
    errors.UnknownSolverError: 2,
    errors.MessageError: 2,
    errors.RecordingError: 2,
    errors.PlantError: 1,
    errors.ServiceRunError: 1,
    errors.WorkerError: 1,
    errors.NodeNotAnswering: 3,
    errors.DriveError: 3,
    errors.ReplayClientError: 3,
    errors.SessionOpenError: 3,
    errors.MissingExtraError: 2,
    errors.RunTimeoutError: 1,
    errors.EngineError: 3,
}
#: the builtin each class also is
BUILTINS = {
    errors.InputError: ValueError,
    errors.ConfigError: ValueError,
    errors.UnknownModeError: ValueError,
    errors.UnknownSolverError: ValueError,
    errors.MessageError: ValueError,
    errors.RecordingError: ValueError,
    errors.PlantError: RuntimeError,
    errors.ServiceRunError: RuntimeError,
    errors.WorkerError: RuntimeError,
    errors.NodeNotAnswering: TimeoutError,
    errors.DriveError: TimeoutError,
    errors.ReplayClientError: TimeoutError,
    errors.SessionOpenError: ConnectionError,
    errors.MissingExtraError: ImportError,
    errors.RunTimeoutError: TimeoutError,
    errors.EngineError: ConnectionError,
}
ATTRIBUTES = {
    errors.InputError: ("argument",),
    errors.ConfigError: ("path", "key", "value"),
    errors.SessionOpenError: ("endpoints",),
    errors.MissingExtraError: ("needed_by", "extra"),
}
CLASSES = list(ARGUMENTS)
RAISE = "PCV_TEST_WORKER_RAISES"  # what raise_in_worker does, for the spawned workers


def sample(cls: type) -> errors.PcvError:
    return cls(*ARGUMENTS[cls])


def assert_same(got: BaseException, want: BaseException) -> None:
    assert type(got) is type(want)
    assert str(got) == str(want) and got.args == want.args
    for name in ATTRIBUTES.get(type(want), ()):
        assert getattr(got, name) == getattr(want, name), name
    assert got.exit_code == want.exit_code


def raise_sample(name: str) -> None:
    """In a spawned worker: raise one instance of the class ``name``."""
    raise sample(getattr(errors, name))


class NotUnpicklable(Exception):
    """The shape of the old ``InputError``: pickles, but does not unpickle."""

    def __init__(self, argument: str, message: str):
        super().__init__(f"{argument}: {message}")


def raise_in_worker(path: str, mode: str, index: int, duration, record) -> None:
    """``run_one`` of :func:`allocator.cli.experiments.run_modes` for the tests: mode ``qp``
    does what ``$PCV_TEST_WORKER_RAISES`` says; any other mode never ends (the parent
    must stop it)."""
    if mode != "qp":
        threading.Event().wait()
    what = os.environ[RAISE]
    if what == "SIGKILL":
        os.kill(os.getpid(), signal.SIGKILL)
    if what == "NotUnpicklable":
        raise NotUnpicklable("argument", "message")
    raise_sample(what)


# ---------------------------------------------------------------- one module, one tree


def test_every_error_class_of_the_project_is_in_allocator_errors():
    outside = []
    for path in [*(ROOT / "allocator").rglob("*.py"), *(ROOT / "sim").rglob("*.py")]:
        if path == ROOT / "allocator" / "errors.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and any(
                re.search(r"(Error|Exception|NotAnswering)$", ast.unparse(base))
                for base in node.bases
            ):
                outside.append(f"{path.relative_to(ROOT)}: {node.name}")
    assert not outside
    defined = {
        value
        for value in vars(errors).values()
        if isinstance(value, type) and issubclass(value, BaseException)
    }
    assert defined == set(CLASSES)  # a new class needs a sample and a documented exit code
    assert set(EXIT_CODES) == set(CLASSES)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_class_has_its_exit_code_and_builtin(cls):
    assert issubclass(cls, errors.PcvError)
    assert cls.exit_code == EXIT_CODES[cls]
    if cls in BUILTINS:
        assert issubclass(cls, BUILTINS[cls])


def test_old_import_names_still_work():
    from allocator.recording.replay_to_node import ReplayClientError
    from allocator.service.waits import NodeNotAnswering
    from pcv_sim import PlantError

    assert (NodeNotAnswering, ReplayClientError, PlantError) == (
        errors.NodeNotAnswering,
        errors.ReplayClientError,
        errors.PlantError,
    )


def test_messages_and_attributes_are_as_before():
    exc = errors.ConfigError("a.toml", "geometry.r", "must be > 0", -1)
    assert str(exc) == "a.toml: geometry.r: must be > 0 (got -1)"
    assert (exc.path, exc.key, exc.value) == ("a.toml", "geometry.r", -1)
    missing = errors.ConfigError("a.toml", "geometry.r", "missing")
    assert str(missing) == "a.toml: geometry.r: missing" and missing.value is None
    exc = errors.InputError("duration", "must be > 0")
    assert str(exc) == "duration: must be > 0" and exc.argument == "duration"


# ---------------------------------------------------------------- pickling


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_round_trips_through_pickle(cls):
    exc = sample(cls)
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
        assert_same(pickle.loads(pickle.dumps(exc, protocol)), exc)


def test_round_trip_keeps_attributes_set_after_construction():
    exc = errors.PlantError("diverged")
    exc.stamp = 1.5
    exc.add_note("a note")
    copy = pickle.loads(pickle.dumps(exc))
    assert copy.stamp == 1.5 and copy.__notes__ == ["a note"]


@pytest.fixture(scope="module")
def spawned():
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield pool


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_arrives_intact_from_a_spawned_worker(spawned, cls):
    # a result that does not unpickle breaks this pool (BrokenProcessPool), never hangs it
    assert_same(spawned.submit(raise_sample, cls.__name__).exception(timeout=WAIT), sample(cls))


# ---------------------------------------------------------------- pcv compare never hangs


def mode_workers() -> list:
    return [p for p in multiprocessing.active_children() if p.name.startswith("pcv-")]


def bounded(function, *args):
    """``function(*args)`` in a thread: its result, or its error raised here; fails
    instead of hanging when it has not returned within :data:`WAIT`."""
    outcome: dict = {}

    def target() -> None:
        try:
            outcome["value"] = function(*args)
        except BaseException as exc:
            outcome["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(WAIT)
    assert not thread.is_alive(), f"{function.__name__} still running after {WAIT:g} s"
    if "error" in outcome:
        raise outcome["error"]
    return outcome.get("value")


def run_modes_directly(what: str, monkeypatch):
    from allocator.cli.experiments import run_modes

    monkeypatch.setenv(RAISE, what)
    return bounded(run_modes, PAPER, ["pinv", "qp"], 2, None, True, None, raise_in_worker)


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_run_modes_raises_the_worker_error_and_stops_the_others(cls, monkeypatch):
    with pytest.raises(cls) as info:
        run_modes_directly(cls.__name__, monkeypatch)
    assert_same(info.value, sample(cls))
    assert "in the worker:" in "\n".join(info.value.__notes__)  # the worker's traceback
    assert not mode_workers()  # the endless pinv worker was stopped


@pytest.mark.parametrize(
    "what, message",
    [
        ("SIGKILL", "mode qp: the worker process ended without a result (killed by SIGKILL)"),
        ("NotUnpicklable", "NotUnpicklable: argument: message"),
    ],
)
def test_run_modes_survives_a_dead_worker_and_an_unpicklable_error(what, message, monkeypatch):
    with pytest.raises(errors.WorkerError, match=re.escape(message)):
        run_modes_directly(what, monkeypatch)
    assert not mode_workers()


def test_run_modes_refuses_no_jobs():
    from allocator.cli.experiments import run_modes

    with pytest.raises(errors.InputError, match="jobs: must be at least 1"):
        run_modes(PAPER, ["qp"], 0, None)


def pcv_compare_with_raising_worker(what: str, tmp_path) -> subprocess.CompletedProcess:
    """``pcv compare`` (modes pinv, qp; qp's worker raises ``what``) in a subprocess."""
    script = (
        "import functools, sys\n"
        "from allocator.cli import experiments\n"
        "from allocator.cli.main import main\n"
        "from tests.test_errors import raise_in_worker\n"
        "experiments.run_modes = functools.partial(experiments.run_modes, "
        "run_one=raise_in_worker)\n"
        f"sys.exit(main(['compare', {PAPER!r}, '--modes', 'pinv,qp', '--jobs', '2', "
        f"'--quiet', '--out', {str(tmp_path / 'out')!r}]))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", script],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=WAIT,
        env={**os.environ, RAISE: what},
        check=False,
    )


@pytest.mark.parametrize(
    "cls",
    [errors.ConfigError, errors.PlantError, errors.NodeNotAnswering],
    ids=lambda c: c.__name__,
)
def test_pcv_compare_exits_with_the_worker_error_code(cls, tmp_path):
    result = pcv_compare_with_raising_worker(cls.__name__, tmp_path)
    assert result.returncode == EXIT_CODES[cls], result.stderr
    assert result.stderr.splitlines() == [f"pcv: error: {sample(cls)}"]
    assert not (tmp_path / "out").exists()


def test_pcv_compare_exits_1_when_a_worker_is_killed(tmp_path):
    result = pcv_compare_with_raising_worker("SIGKILL", tmp_path)
    assert result.returncode == 1, result.stderr
    assert result.stderr.splitlines() == [
        "pcv: error: mode qp: the worker process ended without a result (killed by SIGKILL)"
    ]


# ---------------------------------------------------------------- pcv exit codes


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_pcv_maps_each_error_to_its_exit_code_with_one_line(cls, monkeypatch, capsys):
    from allocator.cli import experiments
    from allocator.cli.main import main

    def handler(args):
        raise sample(cls)

    monkeypatch.setattr(experiments, "_experiment_command", handler)
    assert main(["run", PAPER, "--mode", "qp"]) == EXIT_CODES[cls]
    assert capsys.readouterr().err == f"pcv: error: {sample(cls)}\n"


def test_pcv_interrupted_exits_130(monkeypatch, capsys):
    from allocator.cli import experiments
    from allocator.cli.main import main

    def handler(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiments, "_experiment_command", handler)
    assert main(["compare", PAPER]) == 130
    assert capsys.readouterr().err == "pcv: interrupted\n"


def pcv(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "allocator.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=WAIT,
        check=False,
    )


def test_bad_config_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        Path(PAPER)
        .read_text()
        .replace("speed = 0.2", "speed = -0.2")
        .replace('vehicle = "vehicles/', f'vehicle = "{ROOT}/configs/vehicles/')
    )
    result = pcv("run", str(bad), "--mode", "qp")
    assert result.returncode == 2
    assert result.stderr.splitlines() == [result.stderr.strip()]
    assert result.stderr.startswith(f"pcv: error: {bad}: trajectory.segments[0].speed")


def closed_port() -> str:
    from allocator.service.zenoh_config import endpoint, free_port

    return endpoint(free_port())


CLIENT = ["--zenoh-config", str(ROOT / "configs/zenoh/secure/client.json5")]


@pytest.mark.parametrize(
    "command",
    [["health"], ["drive", PAPER], ["plant", PAPER], ["record", "{tmp}/x.mcap"]],
    ids=lambda c: c[0],
)
def test_no_hub_on_the_connect_endpoint_exits_3_naming_it(command, tmp_path):
    where = closed_port()
    command = [part.format(tmp=tmp_path) for part in command]
    result = pcv(*command, *CLIENT, "--connect", where)
    assert result.returncode == 3, result.stderr
    (line,) = [line for line in result.stderr.splitlines() if not line.startswith("WARNING")]
    assert line.startswith(f"pcv: error: cannot connect to {where}: nothing listens there")
    assert "--zenoh-credentials" in line and ".rs" not in line and "Traceback" not in result.stderr


def test_a_hub_refusing_the_password_is_named_as_a_likely_cause(tmp_path):
    from allocator.service.zenoh_config import loopback_config, open_session

    where = closed_port()
    secure, credentials = ROOT / "configs/zenoh/secure", ROOT / "configs/zenoh/test-credentials"
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('user = "operator"\npassword = "not-the-password"\ntest_only = true\n')
    hub = loopback_config(
        listen=[where],
        config_file=secure / "allocator.json5",
        credentials=credentials / "allocator.toml",
    )
    client = loopback_config(
        connect=[where], config_file=secure / "client.json5", credentials=wrong
    )
    with open_session(hub), pytest.raises(errors.SessionOpenError) as info:
        open_session(client)
    assert info.value.endpoints == (where,)
    assert str(info.value) == (
        f"cannot connect to {where}: nothing listens there (is the "
        "allocator hub running?), or it refused the user/password of "
        "--zenoh-credentials (docs/security.md)"
    )


def test_a_taken_listen_port_exits_3_naming_it():
    from allocator.service.zenoh_config import loopback_config, open_session

    where = closed_port()
    with (
        open_session(loopback_config(listen=[where])),
        pytest.raises(errors.SessionOpenError) as info,
    ):
        open_session(loopback_config(listen=[where]))
    assert str(info.value) == f"cannot listen on {where}: the port is in use (another node on it?)"
    assert info.value.exit_code == 3


def test_no_node_answering_a_peer_exits_3():
    result = pcv("health", "--vehicle", "nobody", "--connect", closed_port(), "--timeout", "1")
    assert result.returncode == 3
    assert result.stderr.splitlines() == [
        "pcv: error: no allocator node answers on pcv/nobody/health within 1 s"
    ]


# ---------------------------------------------------------------- docs


def test_docs_table_lists_every_class_with_its_base_and_exit_code():
    text = (ROOT / "docs" / "api.md").read_text()
    rows = {
        m["name"]: (m["base"], int(m["code"]))
        for m in re.finditer(
            r"^\| `(?P<name>\w+)` \| `(?P<base>\w+)` \| (?P<code>\d+) \|", text, re.MULTILINE
        )
    }
    assert rows == {
        cls.__name__: (BUILTINS.get(cls, Exception).__name__, EXIT_CODES[cls]) for cls in CLASSES
    }


def test_regression_whole_values_in_error_messages_made_megabytes_of_log(caplog):
    """Issue 14: ten 5 MB vehicle ids made 50 MB of log (the whole value in the
    message, logged untruncated). Values in messages and logs are cut to MAX_SHOWN
    characters with their length; short values read as before (their repr)."""
    import logging

    import numpy as np

    from allocator import wire
    from allocator.errors import MAX_SHOWN, ConfigError, MessageError, shown, shown_text
    from allocator.service.health import CounterKind, Health

    assert shown("pcv-1") == "'pcv-1'" and shown([1.0, 2.0]) == "[1.0, 2.0]"
    assert shown_text("short") == "short"
    huge = "v" * 5_000_000
    assert len(shown(huge)) < MAX_SHOWN + 40 and shown(huge).endswith("(5000000 chars)")
    assert shown(list(range(10**6))).endswith("(1000000 entries)")
    assert len(shown(list(range(10**6)))) < MAX_SHOWN + 40
    assert len(str(ConfigError("exp.toml", "name", "bad", huge))) < MAX_SHOWN + 80
    flags = wire.DriverFlags(*(np.zeros(8, dtype=bool),) * 3)
    payload = wire.encode(
        "encoder_frame", wire.EncoderFrame("ok", 0, 0.0, np.zeros(8), np.zeros(8), flags)
    )
    from pcv_proto import pcv_pb2

    message = pcv_pb2.EncoderFrame.FromString(payload)
    message.vehicle = "v" * 700  # the frame under its size cap (1 KiB), the id over MAX_SHOWN
    with pytest.raises(MessageError) as caught:
        wire.decode("encoder_frame", message.SerializeToString())
    assert "vehicle: must match" in str(caught.value) and len(str(caught.value)) < 500
    message.vehicle = huge  # over the cap: refused by its size, before it is parsed
    with pytest.raises(MessageError, match="payload of 5000183 bytes, at most 1024"):
        wire.decode("encoder_frame", message.SerializeToString())
    health = Health("allocator", "pcv-1", logging.getLogger("test.shown"))
    with caplog.at_level(logging.WARNING, logger="test.shown"):
        for _ in range(10):
            health.count(CounterKind.ENCODERS, "bad message", huge)
    assert sum(len(r.getMessage()) for r in caplog.records) < 10 * 500
