"""Simulation: the MJCF scene (``scene``), the platforms' MuJoCo state and actuators (``platforms``),
scripted obstacles (``obstacles``), the design-envelope check (``envelope``) and the per-step loop
(``runner``). With the video renderer, the only importers of mujoco and dm_control."""
