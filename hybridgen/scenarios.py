"""Plant scenarios: named sets of plant parameters (pure Python, used by the runtime).

``standard-mismatch`` is the robustness study's plant: link masses +30 %, a payload at
the tool (0.5 kg for planar arms, 1 kg otherwise), viscous friction 0.5 N·m·s/rad,
Coulomb friction 0.2 N·m (smoothed by ``tanh(q' / coulomb_vel)``), and Gaussian noise
of 0.05 N on the measured force.  The controller keeps the nominal model.
"""

from __future__ import annotations

from .errors import HybridgenError

__all__ = ["SCENARIOS", "plant_scenario"]


def _nominal(spec):
    return {}


def _standard_mismatch(spec):
    planar = str(spec.get("robot", "")).startswith("planar")
    return {"mass_scale": 1.3, "payload": 0.5 if planar else 1.0, "viscous": 0.5, "coulomb": 0.2,
            "lam_noise": 0.05}


SCENARIOS = {"nominal": _nominal, "standard-mismatch": _standard_mismatch}


def plant_scenario(name: str, spec: dict) -> dict:
    """Plant parameters of scenario ``name`` for the package described by ``spec``."""
    if name not in SCENARIOS:
        raise HybridgenError(f"unknown plant scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return SCENARIOS[name](spec)
