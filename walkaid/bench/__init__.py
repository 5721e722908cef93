"""``walkaid bench``: the commands that measure speed, latency and memory, and print them.

One family, one output shape (:mod:`walkaid.bench.report`): each subcommand prints a table
and, with ``--json``, gives the same figures as ``{"bench", "settings", "results", "machine"}``.

- ``bench model FILE``   ms per frame, Hz and peak memory of an exported model (:mod:`.model`)
- ``bench live``         the live loop in real time: capture-to-sound latency, CPU, RSS (:mod:`.live`)
- ``bench soak``         the live loop for minutes against a flickering camera and a stalling sound output (:mod:`.soak`)
- ``bench preprocess``   the fisheye preprocessing, ms per frame (``walkaid.data.fisheye.benchmark``)
- ``bench simulate``     the simulator's rendering speed, frames per second (``walkaid.data.sim.simulate.benchmark``)

Nothing here runs on the wearer's laptop while it warns: the live aid is ``walkaid.runtime``.
"""
