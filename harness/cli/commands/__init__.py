"""Subcommands of ssct-harness, one module each."""
