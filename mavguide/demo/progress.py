"""Live progress of a demo landing, from its Zenoh telemetry (one status line on stderr)."""
from __future__ import annotations

import json
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np


class ProgressMonitor:
    """Live progress from the Zenoh telemetry: one status line on stderr."""

    def __init__(self, zenoh_config: Path | None, vehicle: str):
        self.zenoh_config = zenoh_config
        self.vehicle = vehicle
        self._state: dict[str, Any] = {}  # the latest fields of the state and plan topics
        self._plan: dict[str, Any] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        if not self._stop.is_set():
            self._stop.set()
            self._thread.join(timeout=5.0)
            print(file=sys.stderr)

    def _run(self) -> None:
        from mavguide.telemetry.network.config import ZenohSettings, build_config, open_session

        try:
            file = None if self.zenoh_config is None else str(self.zenoh_config)
            with open_session(build_config(ZenohSettings(config_file=file))) as session:
                for topic in ("state", "plan"):
                    session.declare_subscriber(f"mavguide/{self.vehicle}/{topic}", self._on(topic))
                while not self._stop.wait(0.25):
                    self._print()
        except Exception as exc:  # progress is a nicety: never fail the landing for it
            print(f"\nmavguide demo: no live progress ({exc})", file=sys.stderr)

    def _on(self, topic: str):
        def handler(sample) -> None:
            try:
                data = json.loads(bytes(sample.payload.to_bytes()))
            except (ValueError, AttributeError):
                return
            (self._state if topic == "state" else self._plan).update(data)
        return handler

    def _print(self) -> None:
        s, p = self._state, self._plan
        if not s.get("pos_enu") or p.get("t") is None or p.get("scenario_t") is None:
            return
        r, v = np.array(s["pos_enu"]), np.array(s["vel_enu"])
        since_plan = (s.get("t") or 0.0) - p["t"]  # both on the vehicle's clock
        t = p["scenario_t"] + since_plan
        tgo = p.get("time_to_go", float("nan")) - since_plan
        line = (f"\rt={t:6.2f} s  alt={r[2]:8.1f} m  speed={np.linalg.norm(v):6.1f} m/s  "
                f"tgo={tgo:6.2f} s  plan={1e3 * p.get('compute_s', float('nan')):5.2f} ms  ")
        print(line, end="", file=sys.stderr, flush=True)
