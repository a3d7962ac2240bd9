"""Helpers the tests share: the CLI in this process, synthetic run files, waits on what a run wrote."""
