"""The built-in methods of the paper's comparison (Sec. 4.1), as plugins of `ilad_bench.api`:
`rl` (TRPO on the state), `rl_pc` (TRPO + PointNet + joint learning), `dapg_pc` (DAPG with the
BC-pretrained PointNet) and `ilad` (Eq. 1 + joint learning). They register through the project's
pyproject.toml in the entry-point group `ilad_bench.methods`, like any third-party method."""
