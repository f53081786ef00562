"""Every command line of the project (argparse lives here and nowhere else).

``mavguide <command>`` is :func:`mavguide.cli.main.main`; each command is one module
with ``build_parser()`` and ``main(argv) -> int``; :mod:`mavguide.cli.common` holds
the convention they share (flags, errors, exit codes).
"""
from mavguide.cli.main import main

__all__ = ["main"]
