"""The work of one campaign run, on whichever Dask worker takes it: fly it, make its row.

Everything comes back to the caller as plain data (the row, the gust profile,
the processes' messages): the worker writes nothing but temporary files, so a
cluster's workers need no shared file system with the machine that collects.
"""
from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavguide.campaign.dispersions import RunInputs
from mavguide.campaign.landing import Flight, fly
from mavguide.node.exits import EXIT_CODES, EXIT_CRASHED, EXIT_LANDED, EXIT_NOT_LANDED
from plant_sim.profile import FIELDS

__all__ = ["LANDED", "NOT_LANDED", "FAILED", "RESULT_FIELDS", "COMPARED_FIELDS", "RunResult", "fly_run",
           "vehicle_name"]

LANDED, NOT_LANDED, FAILED = "landed", "not landed", "failed"
#: One row per run: its status, the touchdown, the guidance's figures, the wall times, the inputs.
RESULT_FIELDS = (
    "run", "status", "message", "eps_r", "eps_v", "t", "land_x", "land_y", "vz", "energy", "plans",
    "plan_median_s", "plan_max_s", "saturated_steps", "wall_s", "flight_wall_s", "node_exit", "plant_exit",
    "x0", "y0", "z0", "vx0", "vy0", "vz0", "wind", "wind_model", "gust_seed", "vehicle_seed", "fault",
    *(f"vehicle_{spec.name}" for spec in FIELDS),
)
#: The fields a replay in lockstep repeats bit for bit (the others are wall-clock times).
COMPARED_FIELDS = ("status", "eps_r", "eps_v", "t", "land_x", "land_y", "vz", "energy", "plans",
                   "saturated_steps", "node_exit")
#: Wall seconds a node may fly before it is killed (a 45 s landing takes about 3).
RUN_TIMEOUT = 300.0


@dataclass(frozen=True)
class RunResult:
    """One finished run: its row and what it leaves beside it."""

    row: dict[str, Any]
    touchdown: dict[str, Any]
    summary: dict[str, Any]
    wind: dict[str, Any] | None
    node_stderr: str
    plant_stderr: str
    wall_s: float  # the whole task on the worker
    timings: dict[str, float] = field(default_factory=dict)  # where the landing's wall time went (s)
    files: dict[str, bytes] = field(default_factory=dict)  # its telemetry log, by path (``record``)


def vehicle_name(run: int) -> str:
    """The vehicle name of run ``run`` in its telemetry keys (``mavguide/<name>/...``)."""
    return f"run-{run:06d}" if run >= 0 else "warm-up"


def fly_run(inputs: RunInputs, timeout: float = RUN_TIMEOUT, record: bool = False,
            fly: Callable[..., Flight] = fly, node_args: Sequence[str] = ()) -> RunResult:
    """Fly the run of ``inputs`` in a temporary folder; any error of the run is in its row.

    ``record`` logs the node's telemetry (:mod:`~mavguide.campaign.recording`); ``fly``
    flies the landing (:func:`~mavguide.campaign.landing.fly`: on new processes);
    ``node_args`` go to the node as they are (``--take-back``).
    """
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=f"campaign_{inputs.run}_") as tmp:
        workdir = Path(tmp)
        plant_profile, node_profile = workdir / "vehicle.json", workdir / "nominal.json"
        plant_profile.write_text(json.dumps(inputs.vehicle))
        node_profile.write_text(json.dumps(inputs.nominal))
        plant_args: list[str] = []
        if inputs.faults:
            faults = workdir / "faults.json"
            faults.write_text(json.dumps([{k: v for k, v in f.items() if v is not None} for f in inputs.faults]))
            plant_args = ["--faults", str(faults)]
        try:
            flight = fly(inputs.r0, inputs.v0, workdir, wind=inputs.wind, seed=inputs.gust_seed,
                         wind_model=inputs.wind_model, profile=str(plant_profile), node_profile=str(node_profile),
                         vehicle_seed=inputs.vehicle_seed, timeout=timeout, plant_args=plant_args, node_args=node_args,
                         record=vehicle_name(inputs.run) if record else None)
        except OSError as exc:  # no process could start: the run fails, the campaign goes on
            flight = Flight({"event": "none"}, {}, None, None, 0.0, node_stderr=f"cannot start the run: {exc}")
    row = {**_input_cells(inputs), **_outcome_cells(flight)}
    return RunResult(row=row, touchdown=flight.touchdown, summary=flight.summary, wind=flight.wind,
                     node_stderr=flight.node_stderr, plant_stderr=flight.plant_stderr,
                     wall_s=time.monotonic() - start, timings=dict(flight.timings), files=dict(flight.files))


def _input_cells(inputs: RunInputs) -> dict[str, Any]:
    cells: dict[str, Any] = {"run": inputs.run, "wind": inputs.wind, "wind_model": inputs.wind_model,
                             "gust_seed": inputs.gust_seed, "vehicle_seed": inputs.vehicle_seed, "fault": inputs.fault}
    cells.update(zip(("x0", "y0", "z0"), inputs.r0, strict=True))
    cells.update(zip(("vx0", "vy0", "vz0"), inputs.v0, strict=True))
    cells.update({f"vehicle_{name}": value for name, value in inputs.vehicle.items()})
    return cells


def _outcome_cells(flight: Flight) -> dict[str, Any]:
    td, sm = flight.touchdown, flight.summary
    status, message = _status(flight)
    cells: dict[str, Any] = {"status": status, "message": message, "node_exit": flight.node_code,
                             "plant_exit": flight.plant_code, "wall_s": flight.wall_s,
                             "flight_wall_s": sm.get("wall_flight_s")}
    if td.get("event") == "touchdown":
        r, v = td.get("r_enu", [None] * 3), td.get("v_enu", [None] * 3)
        cells.update(eps_r=td.get("eps_r"), eps_v=td.get("eps_v"), t=td.get("t"), land_x=r[0], land_y=r[1],
                     vz=v[2], saturated_steps=td.get("saturated_steps", 0))
    if "energy" in sm:
        # The thrust the engine delivered (the plant's account when it models an engine), not the commands.
        cells.update(energy=td.get("thrust_energy") or sm["energy"], plans=sm.get("plans"),
                     plan_median_s=sm.get("plan_compute_median_s"), plan_max_s=sm.get("plan_compute_max_s"))
    return cells


def _status(flight: Flight) -> tuple[str, str]:
    """``landed`` / ``not landed`` (the node's verdict) or ``failed`` with the failing part's message."""
    code, sm = flight.node_code, flight.summary
    if code in (EXIT_LANDED, EXIT_NOT_LANDED, EXIT_CRASHED) and "outcome" in sm:
        if code == EXIT_LANDED and flight.touchdown.get("event") == "touchdown":
            return LANDED, ""
        if code != EXIT_LANDED:
            return NOT_LANDED, f"{sm['outcome']}: {sm.get('verdict_reason', '')}".strip(": ")
        return FAILED, f"plant: no touchdown line ({_last_line(flight.plant_stderr) or 'no message'})"
    what = EXIT_CODES.get(code, "killed") if code is not None else "timed out"
    detail = _last_line(flight.node_stderr) or _last_line(flight.plant_stderr) or "no message"
    return FAILED, f"node exit {code} ({what}): {detail}"


def _last_line(text: str) -> str:
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""
