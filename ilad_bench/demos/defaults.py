"""The paper's demonstration settings (Sec. 3.1, Tab. 1 and 3): one place for every module that
defaults to them or labels what differs from them; and the default of the one step the paper's
demos lack, the closing phase after the reach (issue 11 C)."""

from __future__ import annotations

#: Demos per category in the paper's main rows.
PAPER_NUM_DEMOS = 100
#: The "large" rows of Tab. 1.
LARGE_NUM_DEMOS = 1000
#: CEM-MPC's stopping threshold delta (Tab. 3 ablates 0.1).
PAPER_DELTA = 0.06
#: The weight lambda of the object-motion term of CEM-MPC's objective.
PAPER_LAMBDA = 10.0
#: Steps of the demos' closing phase after the reach (not in the paper: its demos stop at delta);
#: profiles set `demos.close_steps` (docs/demos.md, "Closing length").
CLOSE_STEPS = 12
