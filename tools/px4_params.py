"""PX4's parameters behind the ``sih_quad`` profile, read from a running PX4 SIH (PARAM_REQUEST_READ).

A fresh px4 ($PX4_SIH_DIR, docs/px4.md) is started at speed factor 1 and asked for each
parameter by name on its offboard link; the profile's bounds follow from them
(:func:`plant_sim.profile.sih_quad_bounds`) and are printed beside the shipped profile's.

    PX4_SIH_DIR=... .venv/bin/python tools/px4_params.py
"""
from __future__ import annotations

import sys

from plant_sim import px4_sih
from plant_sim.profile import PRESETS, SIH_PARAMS, sih_quad_bounds


def main() -> int:
    reason = px4_sih.skip_reason()
    if reason:
        print(f"px4_params: {reason}", file=sys.stderr)
        return 2
    with px4_sih.Px4Sih(px4_sih.free_instance(avoid=(6, 7))) as px4:
        values = px4_sih.read_params(px4.offboard_port, SIH_PARAMS)
    for name in SIH_PARAMS:
        print(f"{name:<16} {values[name]:g}")
    profile = PRESETS["sih_quad"]
    bounds = sih_quad_bounds(values)
    print("\nbound            from PX4   sih_quad profile")
    for name, value in bounds.items():
        print(f"{name:<16} {value:<10.4g} {getattr(profile, name):.4g}")
    return 0 if all(abs(getattr(profile, k) - v) < 1e-6 for k, v in bounds.items()) else 1


if __name__ == "__main__":
    sys.exit(main())
