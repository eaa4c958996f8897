"""Fallback reasoners: what MemoGuard calls when no remembered action is safe to reuse."""

from memoguard.fallback.base import FallbackRequest, FallbackResult, Reasoner
from memoguard.fallback.planner import PlannerReasoner

__all__ = ["FallbackRequest", "FallbackResult", "Reasoner", "PlannerReasoner"]
