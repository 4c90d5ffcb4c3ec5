"""`ilad-bench bench ...`: benchmarks of the suite's parts. Each prints its figures with the
machine it ran on; none of them is a test."""

from __future__ import annotations

from ilad_bench.cli import dispatch

#: benchmark name -> ("module:function", summary); each function takes argv.
BENCHMARKS: dict[str, tuple[str, str]] = {
    "assets": ("ilad_bench.bench.assets:main", "Cold build of all categories, then a warm rebuild."),
    "env": ("ilad_bench.bench.env:main", "Control steps/s of the relocate task vs MuJoCo Adroit relocate."),
    "demos": ("ilad_bench.bench.demos:main", "Grasp validity, demo reach rate, displacement, demos/hour."),
    "methods": ("ilad_bench.bench.methods:main", "Iterations/minute per method; simulation vs learning time."),
    "control": ("ilad_bench.bench.control:main", "Scripted oracle success/lift under action noise, hand interface v1 vs v2."),
}


def main(argv: list[str]) -> int:
    """Run one benchmark."""
    return dispatch("ilad-bench bench", BENCHMARKS, argv, doc=__doc__ or "")
