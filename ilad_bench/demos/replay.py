"""`python -m ilad_bench.demos.replay --traj-path FILE.h5 [...]`: ManiSkill's
`replay_trajectory` (same arguments) with the suite's relocate tasks registered. Datasets made
since session 6 record their task as `ilad_bench.tasks:ILADRelocate<Category>-v1`, so the plain
`python -m mani_skill.trajectory.replay_trajectory --traj-path FILE.h5` replays them as well;
this wrapper is for older datasets, which record the bare id."""

from __future__ import annotations

import multiprocessing as mp
import sys


def main(argv: list[str] | None = None) -> int:
    """Pin torch's CPU kernels as the `ilad-bench` command does, register the tasks, then run
    ManiSkill's trajectory replay with `argv`."""
    from ilad_bench.numerics import pin_cpu_numerics

    pin_cpu_numerics()  # before torch's first CPU op: the kernels the datasets were made with
    from ilad_bench.tasks import register_tasks

    register_tasks()  # ILADRelocate*-v1, for replay_trajectory's gym.make
    from mani_skill.trajectory import replay_trajectory

    replay_trajectory.main(replay_trajectory.parse_args(argv))
    return 0


if __name__ == "__main__":
    mp.set_start_method("spawn", force=True)
    sys.exit(main(sys.argv[1:]))
