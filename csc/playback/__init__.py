"""Watching a drive: `csc render` (an MP4 of the front camera with the controller's view
drawn over it) and `csc export` (an MCAP of that view, in Foxglove's schemas, to open beside
the bag in Foxglove).

inputs (the extracted tables and the replay's timeline of one drive, read once) -> span
(the bag read again over the span asked for: frames, scans, calibration) -> scene (what
one frame shows, pure) -> draw and strip (presentation, cv2) -> render (the MP4) and
export (the MCAP).
"""
