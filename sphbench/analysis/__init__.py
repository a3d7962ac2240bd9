"""Analysis of run files: cycle indexing, chronometry, isochronism and stability."""
