"""ManiSkill3 relocate tasks of ILAD (paper Sec. 4) and the floating Allegro hand.

Importing this package registers everything explicitly, by calling `register_tasks()`
(idempotent): the agent `floating_allegro_hand_right`, `ILADRelocate-v1` and one alias per
category, `ILADRelocate{Bottle,Remote,Mug,Can,Camera}-v1`.
"""

from ilad_bench.tasks.registration import register_tasks

register_tasks()

__all__ = ["register_tasks"]
