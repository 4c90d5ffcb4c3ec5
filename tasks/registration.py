"""Explicit registration of the relocate tasks and their agent with ManiSkill."""

from __future__ import annotations


def register_tasks() -> None:
    """Register the floating Allegro agent and the relocate envs with ManiSkill (idempotent)."""
    from ilad_bench.tasks.agents.floating_allegro import register_agent
    from ilad_bench.tasks.relocate import register_envs

    register_agent()
    register_envs()
