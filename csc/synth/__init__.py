"""`csc synth`: a synthetic campus drive with consistent sensors, in the USyd format.

`synthesize(out_dir, minutes=..., seed=..., layout=..., storage=...)` drives a loop
around a synthetic University of Sydney campus and writes a bag (odometry, GPS,
/tf_static, VLP-16-like lidar, a fisheye front camera as a USyd video or JPEG topic)
with its ground truth beside it.
"""

from csc.synth.simulate import LAYOUTS, SynthError, SynthParams, SynthResult, synthesize

__all__ = ["LAYOUTS", "SynthError", "SynthParams", "SynthResult", "synthesize"]
