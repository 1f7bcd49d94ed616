"""`python -m csc` runs the command-line interface."""

from csc.cli import main

main()
