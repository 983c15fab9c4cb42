"""The reference suite's recorded trajectories (``shared/reference/``) as test fixtures.

A copy ships in ``tests/data/`` so that the reference tests always run, on any checkout and in
CI; where ``../shared/reference/`` is beside the checkout, the copies must equal it
(``tests/test_movement.py`` checks), so they cannot drift from the project's fixtures.
"""

import json
from pathlib import Path

DATA = Path(__file__).parent / "data"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "reference"
FILES = ("promp_reference.json", "prodmp_reference.json")


def load_reference(name: str) -> dict:
    """The parsed fixture ``name`` (one of :data:`FILES`)."""
    return json.loads((DATA / name).read_text())
