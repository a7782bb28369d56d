"""Outcomes of library work and the command line's exit statuses for them."""

import pytest

from reach.cli.exits import exit_code
from reach.core.outcome import Outcome
from reach.core.progress import NULL_PROGRESS, NullProgress


@pytest.mark.parametrize(("done", "left", "outcome"), [
    (3, 0, Outcome.COMPLETE), (2, 1, Outcome.PARTIAL), (0, 4, Outcome.NOTHING), (0, 0, Outcome.NOTHING)])
def test_outcome_of_items_done_and_left(done, left, outcome):
    assert Outcome.of(done, left) is outcome


def test_exit_statuses_are_those_the_commands_document():
    # build-dataset, denoise and label auto: 0 all done, 3 some left out, 1 nothing.
    assert [exit_code(o) for o in (Outcome.COMPLETE, Outcome.PARTIAL, Outcome.NOTHING)] == [0, 3, 1]


def test_the_null_progress_takes_every_call():
    assert isinstance(NULL_PROGRESS, NullProgress)
    NULL_PROGRESS.start(3, "x", "takes")
    NULL_PROGRESS.advance()
    NULL_PROGRESS.advance(2, note="y")
    NULL_PROGRESS.done()
