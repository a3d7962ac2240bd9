"""sphbench: acquisition and analysis for a spherical mechanical oscillator time base."""

__version__ = "0.1.0"
