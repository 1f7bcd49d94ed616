"""`csc figures`: every figure and table of the paper's results, from the stages' outputs.

`tables` (the density → speed lookup table as CSV, Markdown and LaTeX) and `build` (which
figure comes from which table, written into `figures/`).
"""
