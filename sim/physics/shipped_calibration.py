"""The crossing energy model the physical world drives with, shipped fitted so a fresh install needs no calibration.

Calibrating takes about 3 minutes of MuJoCo, and everything the physical world uses from it is the
four coefficients of `CrossingEnergyModel`. The package ships them (`models/energy_model.json`) with
the calibration hash (`calibrate.model_hash`: scenes, constants, driving code, plan) they were fitted
under. When the hash matches this code, the shipped fit is used (the same floats `fit` gives on the
table: tests check both); otherwise the table is calibrated and cached as before. A change to the
physics therefore never runs on stale coefficients; it pays the calibration once, and whoever changes
the physics refreshes the file with `python -m memoguard.sim.physics.shipped_calibration models/energy_model.json`.
"""

from __future__ import annotations

import platform
import sys
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from memoguard.atomic import write_json_atomic
from memoguard.jsonfile import read_json
from memoguard.sim.physics.calibrate import CAL_COSTS, calibrate, calibration_layouts, model_hash
from memoguard.sim.physics.energy_model import CrossingEnergyModel
from memoguard.sim.physics.settings import CALIBRATION_SEED, CALIBRATION_TRIALS, PhysicsConfig, physics_or_default

SHIPPED = resources.files("memoguard.models") / "energy_model.json"
FORMAT = "memoguard.energy_model"


@lru_cache(maxsize=8)
def plan_hash(trials: int, seed: int, cfg: PhysicsConfig | None = None) -> str:
    """The calibration hash of the physical world's plan: every calibration layout at every cost. Cached:
    it builds every calibration scene (≈ 0.25 s), and a process may build several worlds (replays, tests)."""
    return model_hash(trials, seed, tuple(sorted(calibration_layouts())), CAL_COSTS, physics_or_default(cfg))


@lru_cache(maxsize=1)
def shipped() -> dict[str, Any] | None:
    """The shipped fit, or None when this installation has none."""
    if not SHIPPED.is_file():
        return None
    doc = read_json(SHIPPED, "shipped energy model")
    return doc if isinstance(doc, dict) and doc.get("format") == FORMAT else None


def energy_model(trials: int, seed: int, cfg: PhysicsConfig | None = None) -> CrossingEnergyModel:
    """The shipped fit when it was made under this code and plan, else the fit of the (cached) calibration."""
    doc = shipped()
    if doc is not None and doc.get("model_hash") == plan_hash(trials, seed, cfg) and doc.get("trials") == trials \
            and doc.get("seed") == seed:
        return CrossingEnergyModel(tuple(float(c) for c in doc["coefficients"]))
    return CrossingEnergyModel.fit(calibrate(trials, seed, cfg=cfg)["edges"])


def platform_key() -> str:
    """What decides a float's last bits: the processor, numpy's and MuJoCo's builds. A fit or a golden made
    on one platform is reproduced bit for bit only there (elsewhere to ~1e-15 per step, which accumulates)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()} {cpu} | numpy {np.__version__} | mujoco {mujoco.__version__}"


def fitted_document(trials: int, seed: int, cfg: PhysicsConfig | None = None) -> dict[str, Any]:
    """What to ship: the fit of a full calibration, with the hash and plan it was made under."""
    table = calibrate(trials, seed, cfg=cfg)
    model = CrossingEnergyModel.fit(table["edges"])
    return {"format": FORMAT, "model_hash": plan_hash(trials, seed, cfg), "trials": trials, "seed": seed,
            "platform": platform_key(), "coefficients": list(model.coefficients), "calibration_summary": table["summary"]}


def main(argv: list[str]) -> int:
    """Refresh the shipped file after a physics change: `python -m memoguard.sim.physics.shipped_calibration PATH`."""
    if len(argv) != 1:
        print("usage: python -m memoguard.sim.physics.shipped_calibration models/energy_model.json", file=sys.stderr)
        return 2
    write_json_atomic(Path(argv[0]), fitted_document(CALIBRATION_TRIALS, CALIBRATION_SEED))
    print(f"shipped energy model → {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
