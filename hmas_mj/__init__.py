"""hmas-mj: a MuJoCo testbed for secure, collision-free time-varying formation control of UAV/UGV teams."""

import os

# MuJoCo and dm_control pick their GL backend at import time; offscreen EGL works without a display (and
# on GPUs). A backend the user chose is kept.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
