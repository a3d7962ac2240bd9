"""The ground floor: what every other part of sphbench stands on and which stands on
nothing of sphbench's: the bench's constants and the rate rho (``quantities``), the
errors a user can cause, units and durations, output paths, the bench's configuration,
drive plans, ``--set`` parameters and who owns a bench (``lock``)."""
