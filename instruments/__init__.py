"""Drivers for the bench's instruments. They speak each instrument's real protocol and know
nothing of the simulator: the same code runs against the hardware and against the twins."""
