"""The context layer's lookup table: pedestrian density → the speed a human drove.

`binning` (density and speed bins), `samples` (one sample per detector frame: its person
count and the vehicle speed then, labelled with a road type), `table` (the profile and its
tallies), `paper` (the paper's table, the default before a profile is built), `plot` (the
normalised stacked bars) and `store` (reading extracted drives, writing profiles/).
"""
