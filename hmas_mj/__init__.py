"""hmas-mj: a MuJoCo testbed for secure, collision-free time-varying formation control of UAV/UGV teams."""

__version__ = "0.1.0"
