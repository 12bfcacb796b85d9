"""Subcommands of the nerve-cad CLI, one module each."""
