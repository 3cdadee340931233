"""The Python client example of docs/service.md ("A Python client") and
examples/zenoh_client.py run as written against a running allocator and plant node
(on a free loopback port and its own vehicle id instead of the example's defaults)."""

import re
import subprocess
import sys

import pytest

from allocator.service.zenoh_config import endpoint, free_port
from tests.helpers.service import PAPER, ROOT, Node, PcvProcess, stopped_at_exit

pytestmark = [pytest.mark.dart, pytest.mark.zenoh, pytest.mark.slow]


def example_code() -> str:
    text = (ROOT / "docs" / "service.md").read_text()
    section = text[text.index("## A Python client") :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_documented_client_switches_the_mode_and_reads_states():
    code = example_code()
    assert "tcp/127.0.0.1:7447" in code and '"pcv-1"' in code  # what is replaced below
    where = endpoint(free_port())
    code = code.replace("tcp/127.0.0.1:7447", where).replace('"pcv-1"', '"docs-1"')
    serve = Node("docs-1", "--listen", where)
    with stopped_at_exit(serve):
        serve.wait_for_log("allocator node docs-1")
        # long enough for both clients on a loaded machine: stopped when they are done
        plant = PcvProcess(
            "plant", PAPER, "--vehicle", "docs-1", "--connect", where, "--duration", "600"
        )
        with stopped_at_exit(plant):
            result = subprocess.run(
                [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
            )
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
                ],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=120,
            )
    assert example.returncode == 0, example.stderr
    assert example.stdout.splitlines()[0] == "accepted qp daqp"
    assert len([line for line in example.stdout.splitlines() if line.startswith("seq ")]) == 3
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "accepted qp daqp"
    states = [line for line in lines[1:] if line.startswith("seq ")]
    assert len(states) == 10 and all("mode qp" in line or "mode pinv" in line for line in states)
    assert "mode qp" in states[-1]  # in effect from the next period
