"""Demonstration datasets in ManiSkill's trajectory format (HDF5 + JSON), so
`python -m ilad_bench.demos.replay PATH` (ManiSkill's `replay_trajectory` with the suite's envs
registered) replays them.

`{name}.h5` holds one group `traj_{i}` per demo: `obs/state` (T+1, D), `obs/object_pointcloud`
(T+1, N, 3) (the task's observation keys), `actions` (T, 22), `rewards`, `terminated`,
`truncated`, `success`, `fail`, `touching` (T,; the task's hand-object contact, datasets made
since the closing phase), `env_states/...` (T+1, ...) (the task's `get_state_dict`:
actors, articulations, task variables) and `target_qpos` (22,), the target grasp. `{name}.json`
holds `env_info` (env id, gym kwargs, max episode steps), `ilad` (dataset metadata: category,
split, planner, settings, content hash) and `episodes`: per demo ManiSkill's fields
(episode_id, episode_seed, reset_kwargs, control_mode, elapsed_steps) plus `object_id`,
`grasp_index`, `final_cost` (the planner's cost when it reached delta), `object_displacement`,
`max_object_displacement`, `reached`, and since the closing phase `reach_steps` (the steps up to
delta; the closing and holding steps follow), `end_cost` (the cost at the demo's end) and
`touching_at_end`. `ilad.closing` holds the closing settings (null: the demos end at delta).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ilad_bench.errors import IladBenchError
from ilad_bench.io import atomic_path, atomic_write_json, read_json, sha256_file

FORMAT_VERSION = 1


def _write_tree(group: h5py.Group, data: dict[str, Any]) -> None:
    for k, v in data.items():
        if isinstance(v, dict):
            _write_tree(group.create_group(k, track_order=True), v)
        else:
            group.create_dataset(k, data=np.asarray(v))


def stack_states(states: list[dict]) -> dict:
    """A list of (1, ...) state dicts (one per time step) -> one dict of (T, ...) arrays."""
    first = states[0]
    out = {}
    for k, v in first.items():
        if isinstance(v, dict):
            out[k] = stack_states([s[k] for s in states])
        else:
            out[k] = np.concatenate([np.asarray(s[k].cpu() if hasattr(s[k], "cpu") else s[k]).reshape(1, -1) for s in states])
    return out


def state_at(group: h5py.Group, index: int) -> dict[str, Any]:
    """The env state dict (leaves (1, ...) tensors, as `get_state_dict` gives them) at time step
    `index` of a demo's `env_states` group: what the task's `set_state_dict` restores."""
    import torch

    return {k: state_at(v, index) if isinstance(v, h5py.Group) else torch.as_tensor(np.asarray(v[index])[None]) for k, v in group.items()}


#: Module that registers the suite's tasks: datasets record their task as "module:EnvId"
#: (gymnasium imports the module before making the env), so ManiSkill's own
#: `python -m mani_skill.trajectory.replay_trajectory --traj-path FILE.h5` finds the task.
TASKS_MODULE = "ilad_bench.tasks"


def recorded_env_id(env_id: str) -> str:
    """How a dataset records the task `env_id`: `ilad_bench.tasks:ILADRelocateCan-v1`."""
    return f"{TASKS_MODULE}:{task_env_id(env_id)}"


def task_env_id(env_id: str) -> str:
    """The registered id of a recorded task (datasets made before session 6 record it bare)."""
    return env_id.rpartition(":")[2]


def write_part(path: Path, episode: dict[str, Any], arrays: dict[str, Any], env_info: dict[str, Any]) -> None:
    """One demo as a single-trajectory dataset (`traj_0`), atomically (.h5 then .json)."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            _write_tree(f.create_group("traj_0", track_order=True), arrays)
    atomic_write_json(path.with_suffix(".json"), {"env_info": env_info, "episodes": [dict(episode, episode_id=0)]})


def merge_parts(parts: list[Path], out: Path, meta: dict[str, Any]) -> str:
    """Merge single-demo parts into `out` (.h5 + .json), atomically; returns the .h5 SHA-256."""
    episodes = []
    env_info = None
    with atomic_path(out) as tmp:
        with h5py.File(tmp, "w") as f:
            for i, p in enumerate(parts):
                js = read_json(p.with_suffix(".json"))
                env_info = env_info or js["env_info"]
                with h5py.File(p, "r") as src:
                    src.copy("traj_0", f, f"traj_{i}")
                episodes.append(dict(js["episodes"][0], episode_id=i))
    digest = sha256_file(out)
    atomic_write_json(out.with_suffix(".json"), {"env_info": env_info, "episodes": episodes, "ilad": dict(meta, sha256=digest, format_version=FORMAT_VERSION)})
    return digest


def part_readable(path: Path) -> bool:
    """Whether a part (`write_part`'s .h5 + .json) can be merged: both files open and hold one
    trajectory."""
    try:
        js = read_json(path.with_suffix(".json"))
        with h5py.File(path, "r") as f:
            return "traj_0" in f and "actions" in f["traj_0"] and len(js["episodes"]) == 1
    except (OSError, KeyError, TypeError, ValueError):
        return False


def is_intact(path: Path) -> bool:
    """Whether a merged dataset (`merge_parts`) and its metadata exist and the .h5 matches the
    SHA-256 its .json records (what `load_dataset` checks, as a yes or no)."""
    try:
        want = read_json(path.with_suffix(".json"))["ilad"]["sha256"]
        return path.exists() and sha256_file(path) == want
    except (OSError, KeyError, TypeError, ValueError):
        return False


class Dataset:
    """A demo dataset read into memory; implements `ilad_bench.api.DemoDataset`."""

    def __init__(self, path: Path, info: dict[str, Any], trajs: list[dict[str, Any]]) -> None:
        self.path = path
        self.info = info
        self._trajs = trajs

    def __len__(self) -> int:
        return len(self._trajs)

    @property
    def env_id(self) -> str:
        """The task the demos were recorded in."""
        return task_env_id(self.info["env_info"]["env_id"])

    @property
    def meta(self) -> dict[str, Any]:
        """The suite's dataset metadata (category, split, planner, settings, sha256)."""
        return self.info.get("ilad", {})

    @property
    def episodes(self) -> list[dict[str, Any]]:
        """Per-demo JSON records (object id, final cost, displacement, reached, ...)."""
        return self.info["episodes"]

    def trajectories(self) -> list[dict[str, Any]]:
        """Each: {"obs": {"state": (T, D), "object_pointcloud": (T, N, 3)}, "actions": (T, A),
        "object_id": str}: the observation before each action (the last one dropped)."""
        return self._trajs


def load_dataset(path: str | Path, env_id: str | None = None) -> Dataset:
    """Read a dataset (.h5 or its folder). Raises IladBenchError for a missing or corrupt file,
    or when `env_id` is given and the demos were made for another task."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("*.h5"))
        if len(found) != 1:
            raise IladBenchError(f"{path} holds {len(found)} .h5 datasets; pass the .h5 file itself")
        path = found[0]
    if not path.exists():
        raise IladBenchError(f"demo dataset {path} does not exist; make it with `ilad-bench demos generate`")
    js_path = path.with_suffix(".json")
    try:
        info = read_json(js_path)
    except (OSError, json.JSONDecodeError) as e:
        raise IladBenchError(f"demo dataset metadata {js_path} is missing or corrupt ({e}); regenerate with `ilad-bench demos generate`") from e
    if "env_info" not in info or "episodes" not in info:
        raise IladBenchError(f"{js_path} is not a ManiSkill trajectory JSON (no env_info/episodes)")
    if env_id is not None and task_env_id(str(info["env_info"].get("env_id"))) != task_env_id(env_id):
        raise IladBenchError(
            f"{path} was made for task {info['env_info'].get('env_id')!r}, not {env_id!r}; generate demos for this task with `ilad-bench demos generate`"
        )
    want = info.get("ilad", {}).get("sha256")
    if want is not None and sha256_file(path) != want:
        raise IladBenchError(f"{path} does not match its recorded SHA-256 (corrupt or edited); the command that made it "
                             f"repairs it (re-merged from {path.parent / 'parts'}): run it again, or delete {path.parent} to regenerate")
    trajs = []
    try:
        with h5py.File(path, "r") as f:
            for i, ep in enumerate(info["episodes"]):
                g = f[f"traj_{ep['episode_id']}"]
                trajs.append(
                    {
                        "obs": {k: np.asarray(g["obs"][k][:-1]) for k in g["obs"].keys()},
                        "actions": np.asarray(g["actions"]),
                        "object_id": ep.get("object_id", ""),
                    }
                )
    except (OSError, KeyError) as e:
        raise IladBenchError(f"demo dataset {path} is corrupt ({e}); delete it and regenerate") from e
    return Dataset(path, info, trajs)
