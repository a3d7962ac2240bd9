"""One module a command: each owns its options' rules and calls the library that does the
work (``sphbench.cli`` only wires them); ``simsession`` and ``simfaults`` start the
simulated bench for ``--sim``, the only workflow code that touches the twins."""
