"""The walk simulator: procedural buildings seen through a 180-degree equidistant fisheye.

building.py  a building as plain geometry: corridors, rooms, walls, hazards, materials, light; its clearance
floorplan.py the plan of a building being generated, and finishing it: grids, walls, windows, light
hazards.py   the hazard types and the boxes, cylinders, panes and holes each is made of
generate.py  draws a building for a seed (main corridor, branches, rooms, hazards), or a straight corridor
textures.py  the material pool: procedural textures shared by floors, walls and hazards
camera.py    the fisheye ray model (pixel <-> direction)
render.py    the 2.5D ray caster: one cast per azimuth, then per-pixel height analytics
walker.py    how a sighted person walks through a building (speed, stops, turns): training walks
wearer.py    how the aid's wearer walks: steady routes, hazards found with the cane: evaluation walks
truth.py     per-frame ground truth: is the corridor ahead free, the nearest hazard
simulate.py  ties them together and writes a recorded walk
"""

# Who walks a simulated walk (SimSettings.walker_mode): see wearer.py and walker.py.
WALKERS = ("wearer", "sighted")
# Names the simulator's output: bumped whenever the same seed would give another walk, so that a
# cached walk of an older simulator (the demo's, the warning benchmark's) is never replayed.
SIM_VERSION = "wearer-4"
