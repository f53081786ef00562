"""The node's exit codes, what each means, and the failure that carries one.

Light on purpose: ``mavguide node --help`` lists the codes, and a campaign reads them, without
loading the guidance.
"""
from __future__ import annotations

__all__ = ["EXIT_CODES", "EXIT_LANDED", "EXIT_NOT_LANDED", "EXIT_USAGE", "EXIT_REFUSED", "EXIT_SILENT",
           "EXIT_FAILSAFE", "EXIT_NO_PLAN", "EXIT_CRASHED", "EXIT_ABORTED", "NodeError"]

EXIT_LANDED = 0
EXIT_NOT_LANDED = 1
EXIT_USAGE = 2
EXIT_REFUSED = 3
EXIT_SILENT = 4
EXIT_FAILSAFE = 5
EXIT_NO_PLAN = 6
EXIT_CRASHED = 7
EXIT_ABORTED = 8

#: Every exit code of ``mavguide node`` and what it means (docs/cli.md repeats it).
EXIT_CODES = {
    EXIT_LANDED: "landed: touchdown reported within the landing bounds",
    EXIT_NOT_LANDED: "not landed: the flight time ran out in the air",
    EXIT_USAGE: "bad command line or input file",
    EXIT_REFUSED: "the vehicle refused a command, or cannot be flown from where it is",
    EXIT_SILENT: "the vehicle went silent, or never answered",
    EXIT_FAILSAFE: "the vehicle left the flight (disarmed, left offboard, failsafe) before touchdown and could not "
                   "be taken back",
    EXIT_NO_PLAN: "no landing plan from the vehicle's state",
    EXIT_CRASHED: "crashed: touchdown outside the landing bounds",
    EXIT_ABORTED: "aborted by the node: no safe landing left (the engine short of thrust: it braked to the "
                  "ground), the terminal descent did not reach the ground in time, or the vehicle did not settle at "
                  "the start point",
}


class NodeError(Exception):
    """A failure the node reports in one line and exits on."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code
