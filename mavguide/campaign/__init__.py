"""``mavguide campaign``: thousands of closed-loop SITL landings with dispersions, on Dask.

Modules, each importing only those above it:

- :mod:`~mavguide.campaign.dispersions`: what is dispersed (documented defaults), run ``k``'s draw;
- :mod:`~mavguide.campaign.recording`: a landing's telemetry, on a Zenoh network and a logger of its own;
- :mod:`~mavguide.campaign.landing`: one lockstep landing, a plant and a node process (also ``tools/bench_sitl.py``);
- :mod:`~mavguide.campaign.task`: a run on a worker: fly it, make its row;
- :mod:`~mavguide.campaign.folder`: ``settings.json``, ``results.csv``, ``runs/``, the resume;
- :mod:`~mavguide.campaign.report`: ``report.md`` and the PNGs;
- :mod:`~mavguide.campaign.warm`: a worker's warm plant and node processes, kept between its runs
  (imported on the workers: it needs ``distributed``);
- :mod:`~mavguide.campaign.run`: :func:`run_campaign` and :func:`rerun`.

The executor is :mod:`mavguide.executor`; the command line :mod:`mavguide.cli.campaign`.
"""
from mavguide.campaign.dispersions import (
    DEFAULT_NOMINAL,
    DEFAULT_SPREAD,
    DispersionError,
    Dispersions,
    RunInputs,
    dispersions_from_dict,
    draw_run,
)
from mavguide.campaign.folder import FolderError
from mavguide.campaign.landing import Flight, fly
from mavguide.campaign.report import percentiles
from mavguide.campaign.run import CampaignResult, Replay, rerun, run_campaign
from mavguide.campaign.task import COMPARED_FIELDS, FAILED, LANDED, NOT_LANDED, RESULT_FIELDS, RunResult, fly_run

__all__ = [
    "COMPARED_FIELDS", "DEFAULT_NOMINAL", "DEFAULT_SPREAD", "FAILED", "LANDED", "NOT_LANDED", "RESULT_FIELDS",
    "CampaignResult", "DispersionError", "Dispersions", "Flight", "FolderError", "Replay", "RunInputs", "RunResult",
    "dispersions_from_dict", "draw_run", "fly", "fly_run", "percentiles", "rerun", "run_campaign",
]
