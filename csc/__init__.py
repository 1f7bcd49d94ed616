"""csc: the Pedestrian Aware Contextual Speed Controller, from recorded drives to paper figures."""

__version__ = "0.1.0"
