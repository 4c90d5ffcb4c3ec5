"""Explicit registration of the relocate tasks and their agent with ManiSkill."""

from __future__ import annotations


def register_tasks() -> None:
    """Register the floating Allegro agent and the relocate envs with ManiSkill (idempotent)."""
    from ilad_bench.tasks.agents.floating_allegro import register_agent

    register_agent()
    try:
        from ilad_bench.tasks.relocate import register_envs
    except ImportError:  # relocate.py is being written (issue 3); the agent is usable already
        return
    register_envs()
