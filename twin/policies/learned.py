"""Registers the Q-learning policy ("learned"); it lives in twin.learning.agent."""

from twin.learning.agent import make_learned_policy

__all__ = ["make_learned_policy"]
