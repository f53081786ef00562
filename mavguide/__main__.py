"""``python -m mavguide``: the command line (what the demo, the campaign and the tests start).

A process that has loaded numba's kernels spends long freeing them at exit (0.5 s of garbage
collection alone, seconds on a loaded machine). ``node`` and ``plant-sim`` have written and
flushed all they write when they return (their JSON lines, their logs, their files), so they
end at once, without the interpreter's teardown.
"""
import os
import sys

from mavguide.cli.main import main

#: The commands that end without the teardown.
PROMPT_EXIT = ("node", "plant-sim")

code = main()
if sys.argv[1:2] and sys.argv[1] in PROMPT_EXIT:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
sys.exit(code)
