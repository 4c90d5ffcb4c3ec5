"""ManiSkill agents of the relocate tasks."""

from ilad_bench.tasks.agents.floating_allegro import register_agent

__all__ = ["register_agent"]
