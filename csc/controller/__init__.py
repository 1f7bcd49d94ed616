"""The 3-layer speed controller: legal limit, context (density), proximity; final = min.

Pure functions over arrays of time steps: `legal`, `context`, `path` (the intended path
and a pedestrian's place along it), `proximity` (speed from the allowable braking
distance or time to collision), `final` (the minimum, with optional output limits),
`timeline` (time steps from a drive's tables). `replay` and `plot` do the I/O and figures.
"""
