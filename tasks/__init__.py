"""ManiSkill3 relocate tasks of ILAD (paper Sec. 5) and the floating Allegro hand.

Importing this package registers everything explicitly, by calling `register_tasks()`
(idempotent): the agent `floating_allegro_hand_right`, `ILADRelocate-v1` and one alias per
category, `ILADRelocate{Bottle,Remote,Mug,Can,Camera}-v1`.

```python
import gymnasium as gym
import ilad_bench.tasks
env = gym.make("ILADRelocateMug-v1", obs_mode="state", render_backend="none")
from ilad_bench.tasks import make_vec_env, RelocateTaskFactory
```
"""

from ilad_bench.tasks.registration import register_tasks
from ilad_bench.tasks.factory import RelocateTaskFactory
from ilad_bench.tasks.vec_env import RelocateVecEnv, make_vec_env

register_tasks()

__all__ = ["register_tasks", "make_vec_env", "RelocateTaskFactory", "RelocateVecEnv"]
