"""What a user sees stays what it was: every number of the bundled studies (small size,
every strategy), ``identify --json`` on three logs, ``simulate --json`` and the README's
``Identifier`` tour, bit for bit against ``tests/snapshot/values.json``
(``tests/snapshot/collect.py`` says what is kept and how the snapshot is retaken).

Slow (about ten minutes on 2 cores, mostly compiling); run it after every step of a
refactoring: ``.venv/bin/python -m pytest -m slow tests/test_snapshot.py``.
"""

import json

import pytest

from tests.snapshot.collect import PARTS, VALUES, collect, diff

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def stored():
    return json.loads(VALUES.read_text())


@pytest.mark.parametrize("part", PARTS)
def test_the_numbers_a_user_reads_are_unchanged(stored, part):
    assert part in stored, f"{part} missing from {VALUES}: retake it with --write"
    new = collect([part])
    bad = diff({part: stored[part]}, {part: new[part]}, limit=20)
    assert not bad, "\n".join(bad)
