"""The step semantics' vocabulary: which commands no world can execute."""

from __future__ import annotations

from memoguard.step import StepKind
from memoguard.vocabulary import REFUSED_REASONS


def test_the_refused_reasons_are_the_step_kinds_no_world_can_execute():
    assert {kind.refused for kind in StepKind} - {None} == REFUSED_REASONS
