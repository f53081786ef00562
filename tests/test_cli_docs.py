"""docs/cli.md tells the truth about the node's exit codes."""
import re
from pathlib import Path

from mavguide.node.exits import EXIT_CODES

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def test_node_exit_codes_in_the_docs_are_the_codes():
    row = next(line for line in DOC.read_text().splitlines() if line.startswith("| `node` |"))
    documented = {int(n) for n in re.findall(r"(?:\| |; )(\d+) ", row)}
    assert documented == set(EXIT_CODES)
