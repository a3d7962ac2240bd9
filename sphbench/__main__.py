"""``python -m sphbench``: the command line."""

from sphbench.cli import entry

entry()
