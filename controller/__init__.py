"""The controller side: control laws (TJ, MTJ, CT) as pure functions of (t, measured state, reference,
memory), the robot model the controller knows, and the reference trajectories. Imports nothing of
``plant_fmu``: the controller must face a real rig unchanged."""
