"""What the tests share: the repository's paths, and helpers for services
(:mod:`.service`), access control (:mod:`.acl`), bad inputs (:mod:`.bad_inputs`) and
fuzzing (:mod:`.fuzz_targets`), also used by the scripts of ``bench/``."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  #: the repository
VEHICLE_PATH = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"  #: the paper's vehicle
PAPER = ROOT / "configs" / "paper.toml"  #: the paper's experiment
