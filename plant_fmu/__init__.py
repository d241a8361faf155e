"""The plant side: MJCF models, the FMI 2.0 Co-Simulation FMU around MuJoCo, its builder, and a thin
FMPy wrapper that steps an FMU by variable names. Imports nothing of ``controller``."""
