"""The live aid: frame sources, the fixed-rate loop, hysteresis, warning scheduler, audio, event log.

Only what runs on the wearer's laptop: offline experiments are in ``walkaid.replay``, the
benchmarks in ``walkaid.bench``. What an input names is decided in :mod:`.inputs`.
Hardware sits behind small interfaces (:mod:`.sources`, :mod:`.audio`, :mod:`.clock`,
:mod:`.model`); the loop (:mod:`.loop`) takes them as arguments, so replay and tests pass
other sources, fake models and a virtual clock. The state machines (:mod:`.hysteresis`,
:mod:`.scheduler`) are pure: they take times as arguments and do no I/O.
"""
