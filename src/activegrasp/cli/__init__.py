"""Command line: argv -> config -> one library call per command."""
