"""`csc tune`: the controller's parameters fitted to the human driver, per road type.

* `inputs` loads the drives as the replay sees them, with the people safety is judged
  against (a synthetic drive's truth, else its own tracks) and the driver's braking
  events for a person in the path;
* `evaluate` runs one parameter set over one drive and tallies, per road type, what the
  scores need (speed histograms, safety, events);
* `search` fits each layer per road type, leave-one-drive-out, safety as a hard limit;
* `report` writes `tuned.toml`, `tune.csv` and `tune.md`; `plot` the trade-off figure.
"""
