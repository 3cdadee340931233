"""The Python client example of docs/service.md ("A Python client") and
examples/zenoh_client.py run as written against a running allocator and plant node
(on a free loopback port and its own vehicle id instead of the example's defaults,
and with a longer wait for replies and states: on the shared cores a plant can take
longer than the example's 10 s to start).

The order is set by events, not by how fast each process starts: the documented
client switches the mode before the plant starts (the test waits for the reply on
its output), so every state it prints follows the switch; the example script then
runs against the running plant."""

import re
import subprocess
import sys

import pytest

from allocator.service.zenoh_config import endpoint, free_port
from tests.helpers.service import PAPER, ROOT, Node, PcvProcess, PythonProcess, stopped_at_exit

pytestmark = [pytest.mark.dart, pytest.mark.zenoh, pytest.mark.slow]

WAIT = 60.0  # [s] bound on any one wait (against hangs, not a timing requirement)


def example_code() -> str:
    text = (ROOT / "docs" / "service.md").read_text()
    section = text[text.index("## A Python client") :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_documented_client_switches_the_mode_and_reads_states():
    code = example_code()
    # what is replaced below
    assert "tcp/127.0.0.1:7447" in code and '"pcv-1"' in code and "TIMEOUT = 10.0" in code
    where = endpoint(free_port())
    code = (
        code.replace("tcp/127.0.0.1:7447", where)
        .replace('"pcv-1"', '"docs-1"')
        .replace("TIMEOUT = 10.0", f"TIMEOUT = {WAIT}")
    )
    serve = Node("docs-1", "--listen", where)
    with stopped_at_exit(serve):
        serve.wait_for_log("allocator node docs-1")
        client = PythonProcess("-c", code)
        with stopped_at_exit(client):
            client.wait_for_output("accepted", WAIT)  # the mode is switched: now the plant,
            # which runs until both clients are done
            plant = PcvProcess(
                "plant", PAPER, "--vehicle", "docs-1", "--connect", where, "--duration", "600"
            )
            with stopped_at_exit(plant):
                assert client.wait(5 * WAIT) == 0, client.log
                example = subprocess.run(  # examples/zenoh_client.py: the same client
                    [
                        sys.executable,
                        str(ROOT / "examples" / "zenoh_client.py"),
                        "--connect",
                        where,
                        "--vehicle",
                        "docs-1",
                        "--states",
                        "3",
                        "--timeout",
                        str(WAIT),
                    ],
                    cwd=ROOT,
                    capture_output=True,
                    text=True,
                    timeout=5 * WAIT,
                )
    lines = client.out.splitlines()
    assert lines[0] == "accepted qp daqp"
    states = [line for line in lines[1:] if line.startswith("seq ")]
    # in effect from the next period: the plant started after the reply, so every state
    assert len(states) == 10 and all("mode qp" in line for line in states), lines
    assert example.returncode == 0, example.stderr
    lines = example.stdout.splitlines()
    assert lines[0] == "accepted qp daqp"  # already in effect
    states = [line for line in lines[1:] if line.startswith("seq ")]
    assert len(states) == 3 and all("mode qp" in line for line in states), lines
