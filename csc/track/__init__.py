"""Pedestrian tracks: a constant-velocity Kalman tracker of the fused 3D pedestrians.

`kalman` is the filter (predict, update, Mahalanobis distance), vectorised over tracks;
`tracker` places each scan's matches in the odometry frame, merges duplicates, assigns
them to tracks and keeps the tracks' lives (see its docstring for the method and the
defaults' sources).
"""

from csc.track.tracker import TRACK_COLUMNS, empty_tracks, to_odometry_frame, track_pedestrians

__all__ = ["TRACK_COLUMNS", "empty_tracks", "to_odometry_frame", "track_pedestrians"]
