"""The package structure of docs/architecture.md: no import cycles anywhere, and the
top-level package loads its heavy dependencies only when a name that needs them is used.
(The layer contracts themselves are import-linter's, run by .ci/run.)"""

import subprocess
import sys

import grimp
import pytest

from tests.helpers import PAPER, ROOT

PACKAGES = ("allocator", "pcv_sim", "pcv_proto")


def strongly_connected(graph: grimp.ImportGraph, modules: set[str]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module (the cycles)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.find_modules_directly_imported_by(v) & modules:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(modules):
        if module not in index:
            visit(module)
    return found


def test_no_import_cycles_between_modules():
    """Function-level (lazy) imports count: a cycle hidden behind one is still a cycle.
    Package ``__init__`` modules are left out: importing ``allocator.x`` runs
    ``allocator/__init__`` by Python's rules, not by a dependency of ours."""
    graph = grimp.build_graph(*PACKAGES)
    modules = {
        m
        for m in graph.modules
        if m.startswith(PACKAGES) and m not in PACKAGES and not graph.find_children(m)
    }
    assert strongly_connected(graph, modules) == []


def test_cycle_finder_finds_a_planted_cycle():
    graph = grimp.ImportGraph()
    for name in ("a", "b", "c"):
        graph.add_module(name)
    graph.add_import(importer="a", imported="b")
    graph.add_import(importer="b", imported="c")
    graph.add_import(importer="c", imported="a")
    assert strongly_connected(graph, {"a", "b", "c"}) == [["a", "b", "c"]]


@pytest.mark.parametrize(
    "module, absent",
    [
        (
            "allocator.wire",
            ("pinocchio", "daqp", "zenoh", "mcap", "matplotlib", "dartpy", "pcv_sim"),
        ),
        ("allocator.errors", ("pinocchio", "numpy")),
        ("allocator.model.vehicle", ("pinocchio", "daqp", "google.protobuf")),
        ("allocator.service.node", ("mcap", "matplotlib", "dartpy", "pcv_sim", "ray", "pyarrow")),
        ("allocator.cli.main", ("ray", "pyarrow", "pcv_sim", "dartpy")),
        ("pcv_sim.experiment", ("ray", "pyarrow")),
        ("pcv_sim.campaign.tasks", ("ray",)),  # the engine imports ray when it starts, not before
    ],
)
def test_importing_a_layer_loads_only_what_it_needs(module, absent):
    code = f"import sys, {module}\nprint(','.join(m for m in {absent!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout.strip()
    assert out == "", f"import {module} loaded {out}"


@pytest.mark.dart
def test_pcv_compare_never_imports_ray(tmp_path):
    """Ray is the campaign's engine only (pyproject's import contract, here at run time)."""
    code = (
        "import sys\n"
        "from allocator.cli.main import main\n"
        f"code = main(['compare', {str(PAPER)!r}, '--modes', 'qp', '--duration', '0.01', "
        f"'--jobs', '1', '--quiet', '--out', {str(tmp_path)!r}])\n"
        "print(code, ','.join(m for m in ('ray', 'pyarrow') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    assert out.splitlines()[-1] == "0 ", out


def test_public_names_load_on_first_use():
    code = (
        "import sys, allocator\n"
        "assert 'pinocchio' not in sys.modules\n"
        "from allocator import Controller, load_vehicle\n"
        "assert 'pinocchio' not in sys.modules\n"  # only the numpy backend's law needs it
        "from allocator import ReducedDynamics\n"
        "assert 'pinocchio' in sys.modules\n"
        "assert sorted(allocator.__all__) == sorted(allocator._EXPORTS)\n"
        "missing = [n for n in allocator.__all__ if not hasattr(allocator, n)]\n"
        "assert not missing, missing\n"
    )
    subprocess.run([sys.executable, "-c", code], timeout=120, check=True)


BENCH = sorted(p.stem for p in (ROOT / "bench").glob("*.py") if p.stem != "__init__")


@pytest.mark.parametrize("name", BENCH)
def test_every_benchmark_imports_as_a_module(name):
    """The benchmarks run as ``python3 -m bench.NAME`` and import the package and
    ``tests.helpers``, never via sys.path edits (a moved helper once broke two of them
    unnoticed: nothing imported them)."""
    subprocess.run(
        [sys.executable, "-c", f"import bench.{name}"], cwd=ROOT, timeout=120, check=True
    )
