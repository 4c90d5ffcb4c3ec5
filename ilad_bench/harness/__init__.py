"""The benchmark harness (issue 6): jobs, run folders, evaluation, executors, tables, stats and
the leaderboard. The harness, not the method, owns seeds, run folders, evaluation and tables.

    job.py          one (method, variant, category, seed) job in its run folder; resume logic
    common.py       the result file name, folder slugs, the hashed view of a config (shared)
    evaluate.py     the evaluation protocol (fixed seeds, deterministic actions)
    executors.py    local process pool and Ray
    results.py      reading finished results (skipping partial/corrupt folders)
    tables.py       Tab. 1-3 and the T sweep, with rliable aggregates
    curves.py       learning curves (Fig. 5)
    leaderboard.py  committed results files, schema, README
    provenance.py   git revision, versions, machine, asset and demo hashes

The CheckpointStore and Logger a job hands its method are `ilad_bench.checkpoints`.
"""
