"""The paper's demonstration settings (Sec. 3.1, Tab. 1 and 3): one place for every module that
defaults to them or labels what differs from them."""

from __future__ import annotations

#: Demos per category in the paper's main rows.
PAPER_NUM_DEMOS = 100
#: The "large" rows of Tab. 1.
LARGE_NUM_DEMOS = 1000
#: CEM-MPC's stopping threshold delta (Tab. 3 ablates 0.1).
PAPER_DELTA = 0.06
#: The weight lambda of the object-motion term of CEM-MPC's objective.
PAPER_LAMBDA = 10.0
