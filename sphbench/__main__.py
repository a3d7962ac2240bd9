"""``python -m sphbench``: the command line."""

from sphbench.cli import main

main()
