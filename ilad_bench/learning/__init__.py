"""The shared learning core of the methods (issue 5): NPG/TRPO with GAE and a value baseline,
a Gaussian MLP policy with an optional PointNet encoder, and behaviour cloning (paper Eq. 2).

Modules: `networks` (PointNet, policy, baseline), `gae`, `npg` (CG, Fisher-vector product, KL
step), `bc` (pre-training, joint learning), `rollout` (seeded batched rollouts), `demos` (demo
tensors, lambda schedules), `trainer` (the loop all four methods share), `context` (a local
`MethodContext`), `scripted` (stand-in demos). Its benchmark is `ilad_bench.bench.methods`.
"""
