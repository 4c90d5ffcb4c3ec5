"""Affordance demonstrations (paper Sec. 3.1): grasp synthesis and validation for the floating
Allegro hand, GraspCVAE, human-grasp retargeting, CEM-MPC / RRT planning in the real task, and
replayable datasets in ManiSkill's trajectory format.

```python
from ilad_bench.demos import ensure_demos, load_dataset
path = ensure_demos("bottle", 100)            # generates if missing (resumable); returns the .h5
demos = load_dataset(path)                     # implements ilad_bench.api.DemoDataset
demos.trajectories()[0]["actions"].shape       # (T, 22)
```
Modules are imported lazily, so `import ilad_bench.demos` is cheap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from ilad_bench.demos.defaults import CLOSE_STEPS, PAPER_LAMBDA


def ensure_demos(
    category: str,
    num: int,
    *,
    planner: str = "cem",
    grasp_pose: bool = True,
    delta: float = 0.06,
    profile: str = "quick",
    workers: int = 1,
    out: str | Path | None = None,
    split: str = "train",
    seed: int = 0,
    progress: bool = False,
    object_ids: Sequence[str] | None = None,
    backend: str = "physx_cpu",
    execute: str = "best",
    lam: float = PAPER_LAMBDA,
    reach_open: float = 0.0,
    base_weight: float = 0.0,
    grasp_trials: int = 0,
    close_steps: int = CLOSE_STEPS,
) -> Path:
    """Return the path of the dataset `{category}-{split}-{planner label}-{num}` (.h5), making it
    first if missing; an interrupted generation resumes where it stopped. `profile` is a demo
    profile of `ilad_bench.demos.generate.PROFILES` (smoke, quick, paper); `object_ids` picks the
    objects (default: the profile's first objects of the split); `backend` where the CEM candidates
    are simulated (physx_cpu, or physx_cuda: batched on the GPU); `execute` what CEM-MPC executes
    ("best": the lowest-cost sample, "mean": the refit elite mean; see `ilad_bench.demos.cem`);
    `lam`, `reach_open` and `base_weight` the reach's objective, `grasp_trials` the test of the
    target grasp in the task before the reach, `close_steps` the length of the closing phase
    after it (`generate.DemoSpec`)."""
    from ilad_bench.demos.generate import DemoSpec, generate

    spec = DemoSpec(category, int(num), planner, bool(grasp_pose), float(delta), profile, split, int(seed),
                    tuple(object_ids or ()), backend, execute, lam=float(lam), reach_open=float(reach_open),
                    base_weight=float(base_weight), grasp_trials=int(grasp_trials),
                    close_steps=int(close_steps))
    return generate(spec, out=out, workers=workers, progress=progress)


def load_dataset(path: str | Path, env_id: str | None = None) -> Any:
    """Read a dataset made by `ensure_demos` (an `ilad_bench.api.DemoDataset`); with `env_id`,
    refuse demos recorded in another task."""
    from ilad_bench.demos.dataset import load_dataset as _load

    return _load(path, env_id)


__all__ = ["ensure_demos", "load_dataset"]
