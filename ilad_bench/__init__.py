"""ilad-bench: a reproducible benchmark for ILAD (Qin et al., CoRL 2022) on ManiSkill3.

Subpackages:
  ilad_bench.assets      object categories, procedural generators, mesh import, CoACD, cache
  ilad_bench.tasks       ManiSkill relocate tasks and the floating Allegro hand agent
  ilad_bench.demos       grasp affordances, CEM-MPC planning, demonstration datasets
  ilad_bench.learning    the shared NPG/TRPO core, PointNet, behaviour cloning
  ilad_bench.baselines   the paper's four methods, each a plugin of `ilad_bench.api`
  ilad_bench.harness     seed sweeps, run folders, evaluation, tables, leaderboard

Importing this package is cheap: nothing heavy (torch, sapien) is imported here.
"""

__version__ = "0.1.0"
