"""What the tests share: the repository's paths, and helpers for services
(:mod:`.service`), access control (:mod:`.acl`), bad inputs (:mod:`.bad_inputs`) and
fuzzing (:mod:`.fuzz_targets`), also used by the scripts of ``bench/``."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  #: the repository
VEHICLE_PATH = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"  #: the paper's vehicle
PAPER = ROOT / "configs" / "paper.toml"  #: the paper's experiment


def protoc(proto: str, out: Path) -> Path:
    """Run the pinned protoc (grpcio-tools) on ``proto`` (e.g. ``"proto/pcv.proto"``) as
    the proto header's command does, into ``out``; returns the folder of the generated
    files (``out / "proto"``). Fails the test with protoc's stderr."""
    import subprocess
    import sys

    (out / "proto").mkdir(exist_ok=True)
    command = [
        sys.executable,
        "-m",
        "grpc_tools.protoc",
        "-I",
        ".",
        f"--python_out={out}",
        f"--pyi_out={out}",
        proto,
    ]  # the proto header's command
    run = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    return out / "proto"
