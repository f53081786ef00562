"""``mavguide demo``: one full SITL landing on loopback (processes, progress, plots)."""
from mavguide.demo.run import DemoSettings, PartFailed, fly

__all__ = ["DemoSettings", "PartFailed", "fly"]
