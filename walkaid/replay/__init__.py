"""Replay: recorded walks through the live loop, the report, the demo and the offline experiments.

inputs.py   a walk folder, a video or an image folder as a clock-paced frame source
replay.py   the runtime's loop with a virtual clock, and the files it writes
metrics.py  how well it warned (pure functions over the timeline and the truth)
recorded.py the live loop over a recorded p(t) (tune, the benchmarks, the references' ceiling and floors)
report.py   timeline.png, thumbnails and report.html
video.py    the annotated video (frame, I', probability bar, state, warnings)
demo.py     `walkaid demo`: a cached simulated walk, replayed with the shipped model
tune.py     `walkaid tune`: sweep the hysteresis over cached p(t), write a config snippet
pan.py      `walkaid tune-pan`: does the directional cue point to the hazard's side?
cache.py    fingerprints for what is cached (the folder: walkaid.resources.cache_dir)
commands.py the CLI
"""
