"""``mtjsim bus-timing SCENARIO``: each law's loop on a modelled CAN bus (``bus.timing = "wire"``) at several
bus layouts — the sampled loop's spectral radius with the wire's input delay against the ideal bus's, a wire
co-simulation of each layout that fits its tick, and the bitrate at which each loop loses stability
(docs/bus-timing.md).

- :mod:`.cases` — the laws' cases per scenario and the bus layouts
- :mod:`.stability` — the analysis: ρ at a layout, the scan over the classical bitrate, the bisected edge
- :mod:`.study` — the runs (the kit's case runner), the check against the co-simulation, ``main``
- :mod:`.report` — bus-timing.md / .html / .json and the figures
"""
