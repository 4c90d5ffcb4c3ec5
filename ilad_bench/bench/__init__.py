"""Benchmarks and GPU checks of the suite's parts: the top layer, next to `ilad_bench.commands`
(docs/architecture.md, "Layers"). Nothing in the library imports them.

    assets.py     `ilad-bench bench assets`: cold build of all categories, then a warm rebuild
    env.py        `ilad-bench bench env`: control steps/s of the relocate task vs MuJoCo Adroit
    control.py    `ilad-bench bench control`: the scripted oracle under action noise, interfaces v1/v2
    demos.py      `ilad-bench bench demos`: grasp validity, demo reach rate, demos/hour
    methods.py    `ilad-bench bench methods`: iterations/minute per method
    gpu_tasks.py  GPU check of the relocate task (`scripts/gpu_check.sh`)
    gpu_demos.py  GPU check of demo generation (`scripts/gpu_check.sh`)
"""
