"""Robustness to the plant: the study's detectors, as tuned, on plants that differ more from
the model than the tuning's did.

A scale ``s`` multiplies every per-run scatter of the plant (``uncertainty``: inertia, its
products, thrust, thruster misalignment, centre of mass) and the sensors' noise and biases
(gyro, star tracker, disturbance estimate), and softens the solar arrays: their clamped modes'
frequencies × (1 − :data:`MODE_SHIFT` (s − 1)), an error the model does not know of (the
modes' coupling cannot grow instead: their effective inertia is already most of the bus's
about z, and the config check refuses J − ΔΔᵀ not positive definite). ``s = 1`` is the
study's own plant. The runs are the campaign's (its stream, its draws), so every scale flies
the same random numbers and a difference between scales is the scale's alone; at ``s = 1``
they are the campaign's runs, outcome for outcome.

A scaled config is not checked as a study's is: at × 2 the check that no draw within 6σ makes
the inertia less the modes' not positive definite refuses it, while the draws the runs make
are far inside that (a draw outside stops with the simulator's error).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from mexfdi.errors import ConfigError

#: ``robustness`` without the section (config/schema.yaml): an optional section keeps the
#: config, and so every file's config hash, as it was for a study that does not ask for it.
DEFAULTS: dict[str, Any] = {"scales": [1.0, 1.5, 2.0], "runs": 100, "fault_free_runs": 500}
#: The keys a scale multiplies, by section: what the plant's uncertainty is made of.
SCALED = {
    ("uncertainty",): ("inertia_pct", "products_nm2", "thrust_pct",
                       "thruster_misalignment_deg", "center_of_mass_m"),
    ("sensors", "gyro"): ("arw_deg_per_sqrt_h", "bias_instability_deg_per_h",
                          "bias_sigma_deg_per_h", "scale_factor_ppm"),
    ("sensors", "star_tracker"): ("cross_boresight_arcsec", "about_boresight_arcsec",
                                  "bias_arcsec"),
    ("sensors", "disturbance_estimate"): ("noise_nm", "bias_walk_nm_per_sqrt_s"),
}


#: Relative drop of the arrays' modal frequencies per unit of scale beyond 1: an assumed 10 %,
#: the accuracy of a clamped-mode estimate of an array before its ground test.
MODE_SHIFT = 0.1


def spec(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The ``robustness`` section with its :data:`DEFAULTS`; ``fault_times`` by default the
    campaign's second (its first if it has one only).

    Raises
    ------
    ConfigError
        A fault time that is not one of ``campaign.fault_times``, or more runs than the
        campaign has (the runs are the campaign's).
    """
    times = [float(t) for t in cfg["campaign"]["fault_times"]]
    out = {**DEFAULTS, "fault_times": [times[min(1, len(times) - 1)]],
           **cfg.get("robustness", {})}
    for t in out["fault_times"]:
        if float(t) not in times:
            raise ConfigError(f"config key 'robustness.fault_times': {t!r} is not one of "
                              f"campaign.fault_times {times}")
    return out


def scaled(cfg: Mapping[str, Any], scale: float) -> dict[str, Any]:
    """``cfg`` with the plant's uncertainty scaled by ``scale`` (module notes).

    Raises
    ------
    ConfigError
        ``scale`` not a positive number.
    """
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0:
        raise ConfigError(f"config key 'robustness.scales': {scale!r} is not a positive number")
    out = copy.deepcopy(dict(cfg))
    for path, keys in SCALED.items():
        section = out
        for p in path:
            section = section[p]
        for k in keys:
            section[k] = float(section[k]) * float(scale)
    if scale != 1:
        for mode in out["spacecraft"].get("flexible", {}).get("modes", []):
            mode["frequency_hz"] = float(mode["frequency_hz"]) * (
                1.0 - MODE_SHIFT * (float(scale) - 1.0))
    return out


def scale_name(scale: float) -> str:
    """The file-name form of a scale, ``1.5`` → ``1.5``, ``2.0`` → ``2``."""
    return f"{float(scale):g}"
